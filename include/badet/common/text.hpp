// Reading numbers from text files that may be hostile: the whole file is read into memory once, and
// numbers are parsed with std::from_chars (locale-independent, no silent wrap-around: an integer
// out of its type's range is an error, unlike fscanf's "%d"). Every error names the file and line.
#pragma once

#include <charconv>
#include <cmath>
#include <cstddef>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <stdexcept>
#include <string>
#include <string_view>
#include <system_error>
#include <utility>

#include "badet/common/error.hpp"

namespace badet::detail {

/// The bytes of `file`; throws std::invalid_argument("<where>: cannot open the file") when it
/// cannot be read.
inline std::string read_text_file(const std::filesystem::path& file, std::string_view where) {
  std::ifstream in(file, std::ios::binary);
  require(static_cast<bool>(in), where, "cannot open the file");
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

/// Whitespace-separated numbers of a text held in memory, read in order. The cursor counts lines
/// so that each error says "<file>:<line>: <what>".
class NumberCursor {
 public:
  NumberCursor(std::string_view text, std::string file) : text_(text), file_(std::move(file)) {}

  /// The largest number of tokens the rest of the text can hold: each takes at least one byte and
  /// is followed by a separator or the end. Lets a reader bound a count from a header by the data
  /// actually there before it allocates anything.
  std::size_t max_tokens_left() const { return (text_.size() - pos_) / 2 + 1; }

  /// The next token as an integer in [lo, hi]; throws naming `what` otherwise.
  template <class Int>
  Int next_int(std::string_view what, Int lo, Int hi) {
    const std::string_view tok = next_token(what);
    Int v{};
    const auto [end, ec] = std::from_chars(tok.data(), tok.data() + tok.size(), v);
    if (ec == std::errc::result_out_of_range) fail(std::string(what) + " is out of range, got \"" + std::string(tok) + "\"");
    if (ec != std::errc() || end != tok.data() + tok.size()) {
      fail("expected an integer for " + std::string(what) + ", got \"" + std::string(tok) + "\"");
    }
    if (v < lo || v > hi) {
      fail(std::string(what) + " must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " +
           std::to_string(v));
    }
    return v;
  }

  /// The next token as a finite double; throws naming `what` otherwise.
  double next_double(std::string_view what) {
    const std::string_view tok = next_token(what);
    double v = 0;
    const char* first = tok.data();
    // from_chars takes no leading '+', which C's strtod (and so fscanf) accepts.
    if (tok.size() > 1 && tok.front() == '+') ++first;
    const auto [end, ec] = std::from_chars(first, tok.data() + tok.size(), v);
    // Out of range: a magnitude past the largest double, or a nonzero value below the smallest
    // subnormal; both are rejected rather than read as inf or 0.
    if (ec != std::errc() || end != tok.data() + tok.size() || !std::isfinite(v)) {
      fail("expected a number representable as a finite double for " + std::string(what) + ", got \"" +
           std::string(tok) + "\"");
    }
    return v;
  }

  /// True when only whitespace is left.
  bool at_end() {
    skip_space();
    token_line_ = line_;
    return pos_ == text_.size();
  }

  /// Throws std::invalid_argument("<file>:<line of the last token read>: <what>").
  [[noreturn]] void fail(const std::string& what) const {
    throw std::invalid_argument(file_ + ":" + std::to_string(token_line_) + ": " + what);
  }

 private:
  static bool is_space(char c) { return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\v' || c == '\f'; }

  void skip_space() {
    while (pos_ < text_.size() && is_space(text_[pos_])) {
      if (text_[pos_] == '\n') ++line_;
      ++pos_;
    }
  }

  std::string_view next_token(std::string_view what) {
    skip_space();
    token_line_ = line_;
    if (pos_ == text_.size()) fail("the file ends before " + std::string(what));
    const std::size_t begin = pos_;
    while (pos_ < text_.size() && !is_space(text_[pos_])) ++pos_;
    return text_.substr(begin, pos_ - begin);
  }

  std::string_view text_;
  std::string file_;
  std::size_t pos_{0};
  std::size_t line_{1};
  std::size_t token_line_{1};
};

}  // namespace badet::detail
