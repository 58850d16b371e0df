// Batch bindings of badet._core.batch: many independent sequences on a pool of std::threads with
// the GIL released. Inputs are converted and checked before the pool starts and outputs are built
// after it has joined, so worker threads never touch Python objects. Each sequence is processed
// exactly as it would be alone (its own detector, tracker and pipeline; nothing shared but const
// options), so results do not depend on the number of threads or the order of the sequences.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <exception>
#include <map>
#include <optional>
#include <span>
#include <string>
#include <thread>
#include <vector>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "badet/eval/ap3d.hpp"
#include "badet/pipeline/pipeline.hpp"
#include "badet/sim/detector.hpp"
#include "badet/sim/render.hpp"
#include "badet/tracking/tracker.hpp"
#include "bindings.hpp"
#include "badet/pipeline/reference_detector.hpp"

namespace py = pybind11;

namespace {

using badet::python::Array;
using badet::python::as_float64;
using badet::python::boxes_from;
using badet::python::boxes_to_array;
using badet::python::check_shape;
using badet::python::get_as;
using badet::python::joined;
using badet::python::merged;
using badet::python::value_error;
using badet::python::vec_to_array;
using IntArray = py::array_t<long long, py::array::c_style>;

/// Threads for `num_tasks` tasks: `requested` (0: the hardware's), at most one per task.
std::size_t pool_size(int requested, std::size_t num_tasks) {
  if (requested < 0) value_error("num_threads: must be >= 0 (0: one per hardware thread)");
  std::size_t n = requested > 0 ? static_cast<std::size_t>(requested) : std::max(1u, std::thread::hardware_concurrency());
  return std::max<std::size_t>(1, std::min(n, num_tasks));
}

/// Runs task(i) once for every i in [0, num_tasks) on `num_threads` threads (1: the calling
/// thread). Threads take the next index from a shared counter; after all have joined, the
/// exception of the lowest failed index (if any) is rethrown, so errors are deterministic too.
template <class Task>
void run_pool(std::size_t num_tasks, std::size_t num_threads, const Task& task) {
  std::vector<std::exception_ptr> errors(num_tasks);
  std::atomic<std::size_t> next{0};
  const auto work = [&] {
    for (std::size_t i = next.fetch_add(1); i < num_tasks; i = next.fetch_add(1)) {
      try {
        task(i);
      } catch (...) {
        errors[i] = std::current_exception();
      }
    }
  };
  if (num_threads <= 1) {
    work();
  } else {
    std::vector<std::thread> pool;
    pool.reserve(num_threads);
    for (std::size_t t = 0; t < num_threads; ++t) pool.emplace_back(work);
    for (auto& t : pool) t.join();
  }
  for (const auto& e : errors) {
    if (e) std::rethrow_exception(e);
  }
}

// ---- simulated sequences through the full pipeline ------------------------------------------

/// Which ground truths the evaluation ignores (the benchmark rule of examples/example_common.hpp).
struct GroundTruthRule {
  double min_visibility = 0.1;
  int min_pixels = 20;
  double max_distance = 80;

  bool ignored(const badet::sim::GroundTruthObject& o) const {
    return o.visibility < min_visibility || o.visible_pixels < min_pixels || o.distance() > max_distance;
  }
};

GroundTruthRule ground_truth_rule(const py::object& obj) {
  GroundTruthRule r;
  if (obj.is_none()) return r;
  if (!py::isinstance<py::dict>(obj)) value_error("ground_truth: expected a dict or None");
  static const std::vector<std::string> names{"min_visibility", "min_pixels", "max_distance"};
  for (auto item : py::reinterpret_borrow<py::dict>(obj)) {
    const auto name = py::str(item.first).cast<std::string>();
    if (name == "min_visibility") {
      r.min_visibility = get_as<double>(item.second, name);
    } else if (name == "min_pixels") {
      r.min_pixels = get_as<int>(item.second, name);
    } else if (name == "max_distance") {
      r.max_distance = get_as<double>(item.second, name);
    } else {
      value_error("ground_truth: unknown name '" + name + "', expected one of " + joined(names));
    }
  }
  return r;
}

badet::ReferenceDetectorOptions reference_options(const py::object& obj) {
  badet::ReferenceDetectorOptions o;
  if (!obj.is_none()) {
    if (!py::isinstance<py::dict>(obj)) value_error("reference_options: expected a dict or None");
    for (auto item : py::reinterpret_borrow<py::dict>(obj)) {
      const auto name = py::str(item.first).cast<std::string>();
      if (name == "rows") {
        o.rows = get_as<int>(item.second, name);
      } else if (name == "cols") {
        o.cols = get_as<int>(item.second, name);
      } else {
        value_error("reference_options: unknown name '" + name + "', expected 'rows', 'cols'");
      }
    }
  }
  std::string why;
  if (!o.is_valid(&why)) value_error("reference_options: " + why);
  return o;
}

/// Ground truth of one frame as the evaluation saw it.
struct FrameTruth {
  std::vector<badet::eval::GroundTruthBox> boxes;
  std::vector<int> ids;
  std::vector<int> detection_gt_ids;  ///< per first-stage detection, -1: false positive
};

struct SimRun {
  badet::PipelineResult result;
  std::vector<FrameTruth> truth;
  std::vector<badet::eval::ApResult> ap;  ///< per stage, when evaluated
};

struct SimSetup {
  badet::sim::SequenceOptions sequence;
  badet::sim::DetectorOptions detector;
  std::uint64_t detector_seed{0};
  badet::ReferenceDetectorOptions reference;
  badet::PipelineOptions pipeline;
  GroundTruthRule rule;
  bool evaluate{true};
};

/// One sequence: render, detect (SimulatedMonocularDetector boxes, dense-descriptor features),
/// run badet::Pipeline, and evaluate every stage, as examples/badet_demo does for each seed.
SimRun run_sim_sequence(std::uint64_t seed, const SimSetup& setup) {
  const auto scene = badet::sim::make_scene(seed, setup.sequence);
  const badet::sim::SimulatedMonocularDetector sim_detector(setup.detector, setup.detector_seed);
  const int num_frames = setup.sequence.num_frames;
  SimRun run;
  run.truth.resize(static_cast<std::size_t>(num_frames));
  const badet::sim::Frame* current = nullptr;
  auto source = [&](const badet::PipelineFrame& f) {
    badet::FrameDetections out;
    for (const auto& d : sim_detector.detect(scene, *current)) {
      out.push_back(d.det);
      run.truth[static_cast<std::size_t>(f.index)].detection_gt_ids.push_back(d.gt_id);
    }
    return out;
  };
  badet::ReferenceDetector detector(source, setup.reference);
  badet::PipelineOptions options = setup.pipeline;
  options.online = false;  // offline: finish() gives the result, push()'s output is not used
  badet::Pipeline pipeline(detector, scene.camera, options);
  for (int f = 0; f < num_frames; ++f) {
    const auto frame = badet::sim::render_frame(scene, f);
    current = &frame;
    auto& t = run.truth[static_cast<std::size_t>(f)];
    for (const auto& o : frame.objects) {
      t.boxes.push_back({o.box_cam, o.cls, setup.rule.ignored(o)});
      t.ids.push_back(o.id);
    }
    pipeline.push({f, &frame.image, frame.T_world_cam});
  }
  run.result = pipeline.finish();
  if (setup.evaluate) {
    for (std::size_t s = 0; s < badet::kNumPipelineStages; ++s) {
      badet::eval::ApEvaluator ev;
      for (int f = 0; f < num_frames; ++f) {
        std::vector<badet::Detection> dets;
        for (const auto& b : run.result.stages[s][static_cast<std::size_t>(f)]) {
          badet::Detection d;
          d.cls = b.cls;
          d.score = b.score;
          d.box3d = b.box;
          dets.push_back(d);
        }
        ev.add_frame(dets, run.truth[static_cast<std::size_t>(f)].boxes);
      }
      run.ap.push_back(ev.result());
    }
  }
  return run;
}

py::dict sim_run_dict(std::uint64_t seed, const SimRun& run) {
  py::dict d = badet::python::pipeline_result_dict(run.result);
  d["seed"] = seed;
  py::list truth;
  for (const auto& t : run.truth) {
    std::vector<badet::Box3D<double>> boxes;
    py::array_t<bool> ignore(static_cast<py::ssize_t>(t.boxes.size()));
    for (std::size_t j = 0; j < t.boxes.size(); ++j) {
      boxes.push_back(t.boxes[j].box);
      ignore.mutable_data()[j] = t.boxes[j].ignore;
    }
    py::dict g;
    g["boxes"] = boxes_to_array(boxes);
    g["ignore"] = ignore;
    g["ids"] = vec_to_array(std::vector<long long>(t.ids.begin(), t.ids.end()));
    g["detection_gt_ids"] = vec_to_array(std::vector<long long>(t.detection_gt_ids.begin(), t.detection_gt_ids.end()));
    truth.append(g);
  }
  d["ground_truth"] = truth;
  if (!run.ap.empty()) {
    py::list ap;
    for (const auto& r : run.ap) ap.append(badet::python::ap_result_dict(r));
    d["ap"] = ap;
  } else {
    d["ap"] = py::none();
  }
  return d;
}

std::vector<std::uint64_t> seeds_from(const py::handle& obj) {
  try {
    return obj.cast<std::vector<std::uint64_t>>();
  } catch (const py::cast_error&) {
    value_error("seeds: expected a sequence of non-negative integers");
  }
}

py::list run_sim_pipelines(const py::handle& seeds_obj, int num_threads, const py::object& sequence_options,
                           std::uint64_t detector_seed, const py::object& detector_options,
                           const py::object& reference_opts, const py::object& pipeline_options,
                           const py::object& ground_truth, bool evaluate) {
  const auto seeds = seeds_from(seeds_obj);
  SimSetup setup;
  setup.sequence = badet::python::sequence_options_from(sequence_options, py::kwargs());
  setup.sequence.render = true;  // the reference detector computes its features from pixels
  setup.detector = badet::python::detector_options_from(detector_options);
  setup.detector_seed = detector_seed;
  setup.reference = reference_options(reference_opts);
  setup.pipeline = badet::python::pipeline_options_from(merged(pipeline_options, py::kwargs()));
  setup.rule = ground_truth_rule(ground_truth);
  setup.evaluate = evaluate;
  const auto threads = pool_size(num_threads, seeds.size());
  std::vector<SimRun> runs(seeds.size());
  {
    py::gil_scoped_release release;
    run_pool(seeds.size(), threads, [&](std::size_t i) { runs[i] = run_sim_sequence(seeds[i], setup); });
  }
  py::list out;
  for (std::size_t i = 0; i < seeds.size(); ++i) out.append(sim_run_dict(seeds[i], runs[i]));
  return out;
}

// ---- the tracker over many sequences of boxes -----------------------------------------------

struct TrackFrame {
  std::vector<badet::Box3D<double>> boxes;
  std::vector<double> scores;
  std::optional<badet::SE3<double>> T_world_cam;
};

/// One frame: a dict {"boxes": (N, 7), "scores": (N,), "T_world_cam": (4, 4) optional} or a tuple
/// (boxes, scores[, T_world_cam]); `name` is the frame's place, e.g. "sequences[2][5]".
TrackFrame track_frame_from(const py::handle& obj, const std::string& name) {
  py::object boxes, scores, pose = py::none();
  if (py::isinstance<py::dict>(obj)) {
    const auto d = py::reinterpret_borrow<py::dict>(obj);
    for (auto item : d) {
      const auto k = py::str(item.first).cast<std::string>();
      if (k != "boxes" && k != "scores" && k != "T_world_cam") {
        value_error(name + ": unknown key '" + k + "', expected 'boxes', 'scores', 'T_world_cam'");
      }
    }
    if (!d.contains("boxes") || !d.contains("scores")) value_error(name + ": needs keys 'boxes' and 'scores'");
    boxes = d["boxes"];
    scores = d["scores"];
    if (d.contains("T_world_cam")) pose = d["T_world_cam"];
  } else if (py::isinstance<py::tuple>(obj) || py::isinstance<py::list>(obj)) {
    const auto t = py::reinterpret_borrow<py::sequence>(obj);
    if (t.size() != 2 && t.size() != 3) value_error(name + ": expected (boxes, scores) or (boxes, scores, T_world_cam)");
    boxes = t[0];
    scores = t[1];
    if (t.size() == 3) pose = t[2];
  } else {
    value_error(name + ": expected a dict with 'boxes' and 'scores' or a tuple (boxes, scores[, T_world_cam])");
  }
  TrackFrame f;
  const std::string bname = name + "['boxes']", sname = name + "['scores']", pname = name + "['T_world_cam']";
  f.boxes = boxes_from(boxes, bname.c_str());
  const Array s = as_float64(scores, sname.c_str());
  check_shape(s, sname.c_str(), {static_cast<py::ssize_t>(f.boxes.size())}, 0, "(N,), one score per box");
  f.scores.assign(s.data(), s.data() + s.shape(0));
  for (std::size_t i = 0; i < f.boxes.size(); ++i) {
    if (!std::isfinite(f.scores[i])) value_error(sname + ": must be finite, entry " + std::to_string(i) + " is not");
  }
  if (!pose.is_none()) f.T_world_cam = badet::python::pose_from(pose, pname.c_str());
  return f;
}

py::list track_sequences(const py::handle& sequences, int num_threads, const py::object& options,
                         const py::kwargs& kwargs) {
  const auto tracker_options = badet::python::tracker_options_from(merged(options, kwargs));
  if (!py::isinstance<py::sequence>(sequences) || py::isinstance<py::str>(sequences)) {
    value_error("sequences: expected a list of sequences, each a list of frames");
  }
  std::vector<std::vector<TrackFrame>> input;
  const auto seqs = py::reinterpret_borrow<py::sequence>(sequences);
  for (std::size_t k = 0; k < seqs.size(); ++k) {
    const std::string sname = "sequences[" + std::to_string(k) + "]";
    const py::object seq = seqs[k];
    if (!py::isinstance<py::sequence>(seq) || py::isinstance<py::str>(seq) || py::isinstance<py::dict>(seq)) {
      value_error(sname + ": expected a list of frames");
    }
    const auto frames = py::reinterpret_borrow<py::sequence>(seq);
    std::vector<TrackFrame> fs;
    bool posed = false;
    for (std::size_t f = 0; f < frames.size(); ++f) {
      const std::string fname = sname + "[" + std::to_string(f) + "]";
      fs.push_back(track_frame_from(frames[f], fname));
      if (f == 0) posed = fs.back().T_world_cam.has_value();
      if (fs.back().T_world_cam.has_value() != posed) {
        value_error(fname + ": T_world_cam must be given for every frame of a sequence or for none");
      }
    }
    input.push_back(std::move(fs));
  }
  std::vector<std::vector<std::vector<long long>>> ids(input.size());
  {
    py::gil_scoped_release release;
    run_pool(input.size(), pool_size(num_threads, input.size()), [&](std::size_t k) {
      badet::tracking::Tracker<double> tracker(tracker_options);
      for (const auto& f : input[k]) {
        const auto tracked = tracker.update(f.boxes, std::span<const double>(f.scores),
                                            f.T_world_cam ? &*f.T_world_cam : nullptr);
        ids[k].push_back(badet::python::ids_per_detection(tracked, f.boxes.size()));
      }
    });
  }
  py::list out;
  for (const auto& seq : ids) {
    py::list frames;
    for (const auto& f : seq) frames.append(vec_to_array(f));
    out.append(frames);
  }
  return out;
}

}  // namespace

namespace badet::python {

void bind_batch(py::module_& m) {
  py::module_ sub = m.def_submodule(
      "batch", "Many independent sequences on a pool of C++ threads with the GIL released (see docs/python.md).");

  sub.def("run_sim_pipelines", &run_sim_pipelines, py::arg("seeds"), py::arg("num_threads") = 0, py::kw_only(),
          py::arg("sequence_options") = py::none(), py::arg("detector_seed") = 0,
          py::arg("detector_options") = py::none(), py::arg("reference_options") = py::none(),
          py::arg("pipeline_options") = py::none(), py::arg("ground_truth") = py::none(),
          py::arg("evaluate") = true,
          "Runs the BA-Det pipeline on the simulated sequence of every seed, as examples/badet_demo does per seed:\n"
          "render (badet.sim options `sequence_options`), detect with the C++ SimulatedMonocularDetector\n"
          "(`detector_seed`, `detector_options`) and the reference detector's dense-descriptor RoI features\n"
          "(`reference_options`: rows, cols), run badet::Pipeline (`pipeline_options`: the names badet.Pipeline\n"
          "takes) and, when `evaluate`, score every stage with 3D AP / APH against the ground truth (`ground_truth`:\n"
          "min_visibility 0.1, min_pixels 20, max_distance 80 decide which objects are ignored).\n"
          "Sequences run on `num_threads` C++ threads (0: one per hardware thread) with the GIL released; each\n"
          "is independent and deterministic, so the result does not depend on num_threads. Returns one dict per\n"
          "seed, in order: what badet.Pipeline.finish() returns ('stages', 'stage_names', 'tracklets', 'stats')\n"
          "plus 'seed', 'ground_truth' (per frame: boxes (M, 7) camera frame, ignore (M,), ids (M,),\n"
          "detection_gt_ids (N,) of the first-stage detections, -1 for false positives) and 'ap' (per stage the\n"
          "dict of badet.evaluation.ApEvaluator.result(), or None). No Python code runs on the worker threads;\n"
          "for a Python detector use badet.Pipeline per sequence, in processes (python/examples/distributed_dask.py):\n"
          "Python callbacks on threads would serialise on the GIL.");

  sub.def("track_sequences", &track_sequences, py::arg("sequences"), py::arg("num_threads") = 0,
          py::arg("options") = py::none(),
          "Runs one badet.Tracker per sequence on `num_threads` C++ threads (0: one per hardware thread) with the\n"
          "GIL released. `sequences`: a list of sequences, each a list of frames, each frame a dict {'boxes':\n"
          "(N, 7), 'scores': (N,), 'T_world_cam': (4, 4) optional} or a tuple (boxes, scores[, T_world_cam]);\n"
          "the pose is given for every frame of a sequence or for none. Options (dict and/or keywords) are\n"
          "badet.Tracker's. Returns per sequence a list of (N,) int64 track ids per frame (-1: not reported),\n"
          "identical to Tracker.update frame by frame. Bad shapes, dtypes or non-finite values raise ValueError\n"
          "naming the frame, e.g. \"sequences[2][5]['boxes']\".");
}

}  // namespace badet::python
