// Plain SVG figures for the examples: panels with metric axes (ticks at 1, 2, 5 x 10^k), optional
// equal aspect, polylines, polygons, markers, text and legends.
//
// Written here because no maintained C++ plotting library is packaged in Debian (Matplot++ and
// sciplot are not) and an SVG figure is a few hundred lines of text; the examples must not need
// Python to draw their pictures.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

namespace badet::examples::svg {

/// Text with &, < and > escaped.
inline std::string escaped(const std::string& s) {
  std::string out;
  for (const char c : s) {
    if (c == '&') out += "&amp;";
    else if (c == '<') out += "&lt;";
    else if (c == '>') out += "&gt;";
    else out += c;
  }
  return out;
}

inline std::string number(double x, int decimals = 2) {
  char s[48];
  std::snprintf(s, sizeof s, "%.*f", decimals, x);
  return s;
}

/// The tick step for `range` with about `target` intervals: 1, 2 or 5 times a power of ten.
inline double nice_step(double range, int target) {
  const double raw = range / std::max(target, 1);
  const double p = std::pow(10.0, std::floor(std::log10(raw)));
  for (const double m : {1.0, 2.0, 5.0}) {
    if (m * p >= raw) return m * p;
  }
  return 10 * p;
}

/// A line style: colour, width (px) and an SVG dash array ("" solid).
struct Stroke {
  std::string colour{"#000"};
  double width{1.0};
  std::string dash{};
};

/// A figure of `width` x `height` px on a white background; elements are appended in drawing order.
class Figure {
 public:
  Figure(double width, double height) : width_(width), height_(height) {}

  void text(double x, double y, const std::string& s, double size = 12, const std::string& anchor = "start",
            const std::string& colour = "#000", const std::string& extra = "") {
    body_ << "<text x='" << number(x) << "' y='" << number(y) << "' font-size='" << size << "' text-anchor='" << anchor
          << "' fill='" << colour << "'" << extra << ">" << escaped(s) << "</text>\n";
  }
  void line(double x1, double y1, double x2, double y2, const Stroke& s) {
    body_ << "<line x1='" << number(x1) << "' y1='" << number(y1) << "' x2='" << number(x2) << "' y2='" << number(y2)
          << "'" << style(s) << "/>\n";
  }
  void rect(double x, double y, double w, double h, const Stroke& s, const std::string& fill = "none") {
    body_ << "<rect x='" << number(x) << "' y='" << number(y) << "' width='" << number(w) << "' height='" << number(h)
          << "' fill='" << fill << "'" << style(s) << "/>\n";
  }
  /// A path through pixel points, closed when `closed`.
  void path(const std::vector<Eigen::Vector2d>& px, const Stroke& s, bool closed, const std::string& fill = "none") {
    if (px.empty()) return;
    body_ << "<path d='";
    for (std::size_t k = 0; k < px.size(); ++k) body_ << (k == 0 ? "M" : "L") << number(px[k].x()) << "," << number(px[k].y()) << " ";
    body_ << (closed ? "Z" : "") << "' fill='" << fill << "'" << style(s) << "/>\n";
  }
  void raw(const std::string& element) { body_ << element << "\n"; }

  void write(const std::filesystem::path& file) const {
    std::ofstream out(file);
    if (!out) throw std::runtime_error("cannot write " + file.string());
    out << "<svg xmlns='http://www.w3.org/2000/svg' width='" << number(width_, 0) << "' height='" << number(height_, 0)
        << "' viewBox='0 0 " << number(width_, 0) << " " << number(height_, 0)
        << "' font-family='DejaVu Sans, Arial, sans-serif'>\n<rect width='100%' height='100%' fill='white'/>\n"
        << body_.str() << "</svg>\n";
  }

 private:
  static std::string style(const Stroke& s) {
    std::string out = " stroke='" + s.colour + "' stroke-width='" + number(s.width) + "'";
    if (!s.dash.empty()) out += " stroke-dasharray='" + s.dash + "'";
    return out;
  }

  double width_, height_;
  std::ostringstream body_;
};

/// A panel: the pixel rectangle (left, top, width, height) showing data [x0, x1] x [y0, y1], y up.
class Axes {
 public:
  /// With `equal_aspect` the data range of one axis is widened about its centre so that one unit
  /// has the same length in pixels along both axes.
  Axes(double left, double top, double width, double height, double x0, double x1, double y0, double y1,
       bool equal_aspect)
      : left_(left), top_(top), width_(width), height_(height), x0_(x0), x1_(x1), y0_(y0), y1_(y1) {
    if (!(x1_ > x0_)) {
      x0_ -= 0.5;
      x1_ += 0.5;
    }
    if (!(y1_ > y0_)) {
      y0_ -= 0.5;
      y1_ += 0.5;
    }
    if (equal_aspect) {
      const double scale = std::max((x1_ - x0_) / width_, (y1_ - y0_) / height_);  // units per px
      const double cx = 0.5 * (x0_ + x1_), cy = 0.5 * (y0_ + y1_);
      x0_ = cx - 0.5 * scale * width_;
      x1_ = cx + 0.5 * scale * width_;
      y0_ = cy - 0.5 * scale * height_;
      y1_ = cy + 0.5 * scale * height_;
    }
  }

  Eigen::Vector2d px(double x, double y) const {
    return {left_ + (x - x0_) / (x1_ - x0_) * width_, top_ + (y1_ - y) / (y1_ - y0_) * height_};
  }
  std::vector<Eigen::Vector2d> px(const std::vector<Eigen::Vector2d>& data) const {
    std::vector<Eigen::Vector2d> out;
    out.reserve(data.size());
    for (const auto& d : data) out.push_back(px(d.x(), d.y()));
    return out;
  }
  bool contains(double x, double y) const { return x >= x0_ && x <= x1_ && y >= y0_ && y <= y1_; }

  /// Frame, light grid at the ticks, tick labels (`decimals` digits; -1: as the step needs) and
  /// axis labels outside the panel, and a title above it (none when empty).
  void draw_frame(Figure& fig, const std::string& xlabel, const std::string& ylabel, const std::string& title,
                  int ticks = 5, int decimals = -1) const {
    const Stroke grid{"#e4e4e4", 1.0, ""}, frame{"#555", 1.0, ""};
    const double sx = nice_step(x1_ - x0_, ticks), sy = nice_step(y1_ - y0_, ticks);
    const int dx = decimals >= 0 ? decimals : std::max(0, -static_cast<int>(std::floor(std::log10(sx) + 1e-9)));
    const int dy = decimals >= 0 ? decimals : std::max(0, -static_cast<int>(std::floor(std::log10(sy) + 1e-9)));
    for (double x = std::ceil(x0_ / sx - 1e-9) * sx; x <= x1_ + 1e-9 * sx; x += sx) {
      const auto p = px(x, y0_);
      fig.line(p.x(), top_, p.x(), top_ + height_, grid);
      fig.line(p.x(), top_ + height_, p.x(), top_ + height_ + 4, frame);
      fig.text(p.x(), top_ + height_ + 16, number(std::abs(x) < 1e-12 ? 0.0 : x, dx), 11, "middle", "#333");
    }
    for (double y = std::ceil(y0_ / sy - 1e-9) * sy; y <= y1_ + 1e-9 * sy; y += sy) {
      const auto p = px(x0_, y);
      fig.line(left_, p.y(), left_ + width_, p.y(), grid);
      fig.line(left_ - 4, p.y(), left_, p.y(), frame);
      fig.text(left_ - 7, p.y() + 4, number(std::abs(y) < 1e-12 ? 0.0 : y, dy), 11, "end", "#333");
    }
    fig.rect(left_, top_, width_, height_, frame);
    fig.text(left_ + 0.5 * width_, top_ + height_ + 34, xlabel, 12, "middle");
    const double yl = top_ + 0.5 * height_;
    fig.text(left_ - 44, yl, ylabel, 12, "middle", "#000",
             " transform='rotate(-90 " + number(left_ - 44) + " " + number(yl) + ")'");
    if (!title.empty()) fig.text(left_, top_ - 8, title, 13, "start");
  }

  /// A polyline through data points, clipped to the panel by an SVG clip path.
  void polyline(Figure& fig, const std::vector<Eigen::Vector2d>& data, const Stroke& s, bool closed = false) const {
    fig.raw("<g clip-path='url(#" + clip_id(fig) + ")'>");
    fig.path(px(data), s, closed);
    fig.raw("</g>");
  }

  /// Legend entries (stroke, label) in a box at the panel's bottom-right corner, or beside the
  /// panel's top-right corner when `outside` (leave that much room to the right of the panel).
  void legend(Figure& fig, const std::vector<std::pair<Stroke, std::string>>& entries, bool outside = false) const {
    double w = 0;
    for (const auto& e : entries) w = std::max(w, 6.6 * static_cast<double>(e.second.size()));
    w += 40;
    const double h = 18.0 * static_cast<double>(entries.size()) + 8;
    const double x = outside ? left_ + width_ + 12 : left_ + width_ - w - 8;
    const double y = outside ? top_ : top_ + height_ - h - 8;
    fig.rect(x, y, w, h, Stroke{"#aaa", 1.0, ""}, "rgba(255,255,255,0.9)");
    for (std::size_t k = 0; k < entries.size(); ++k) {
      const double yk = y + 14 + 18.0 * static_cast<double>(k);
      fig.line(x + 8, yk - 4, x + 30, yk - 4, entries[k].first);
      fig.text(x + 36, yk, entries[k].second, 11);
    }
  }

 private:
  // One clip path per panel, defined at its first use.
  std::string clip_id(Figure& fig) const {
    const std::string id = "clip" + number(left_, 0) + "_" + number(top_, 0);
    if (!clip_defined_) {
      fig.raw("<defs><clipPath id='" + id + "'><rect x='" + number(left_) + "' y='" + number(top_) + "' width='" +
              number(width_) + "' height='" + number(height_) + "'/></clipPath></defs>");
      clip_defined_ = true;
    }
    return id;
  }

  double left_, top_, width_, height_;
  double x0_, x1_, y0_, y1_;
  mutable bool clip_defined_{false};
};

}  // namespace badet::examples::svg
