#pragma once
/// @file compress.h
/// Mesh-animation compression: a rig chosen, quantised and coded (.hsk, hsk.h) to meet a budget of bits per vertex
/// per frame, or an error, with the smallest file. bpvf = 8 · (file size in bytes) / (N · P); the rest mesh is not
/// counted (the decoder has it).
///
/// The search fits dense rigs (fit.h) for a few handle counts H. For each, it tries sparser weights (each vertex's K
/// largest, re-solved), and for each of those every pair of weight and transform bit depths: the weights are
/// quantised first, the transforms re-solved for the quantised weights, then quantised. Sizes come from the encoder
/// itself at a fast zstd level, scaled by how much the file's level shrinks one candidate of the handle count; the
/// chosen file's real size is checked (and another chosen if it is over the budget). The error of a candidate is
/// measured on the rig that the decoder rebuilds, predicted first from the errors of the weights' and the transforms'
/// quantisation alone, and measured for the best few.

#include <hyperskin/fit.h>
#include <hyperskin/io/hsk.h>

#include <string>
#include <vector>

namespace hyperskin::io {

struct CompressOptions {
  double bpvf = 0;          ///< the budget: at most this many bits per vertex per frame (0: none, then target_error)
  double target_error = 0;  ///< or: the smallest file whose E_RMS is at most this (0: none)
  FitOptions fit;           ///< the fits' options (their handles are what the search chooses)
  int max_handles = 0;      ///< the most handles to try; 0 = min(3P + 1, N, 256)
  int level = 19;           ///< zstd's level for the file (the search measures sizes at level 3)
};

/// One quantised rig the search measured.
struct CompressTrial {
  int handles = 0;
  int influences = 0;  ///< K: the most non-zero weights of any vertex (after quantisation)
  int weight_bits = 0, transform_bits = 0;
  size_t bytes = 0;  ///< the file's size: exact for CompressResult::chosen and the sweep, else an estimate (a few %)
  double bpvf = 0;
  double e_rms = -1, kg_error = -1;  ///< of the decoded animation; −1 if not measured
  double seconds = 0;                ///< the fit's seconds for this H (the same for every trial of one H)
};

struct CompressResult {
  HskFile file;
  std::string bytes;        ///< the .hsk file
  Metrics metrics;          ///< of the decoded animation against the input
  CompressTrial chosen;     ///< what the file holds (bytes and bpvf as written)
  std::vector<CompressTrial> trials;  ///< every measured trial, in the order measured
  std::vector<std::string> warnings;
};

/// Searches for the rig and quantisation (see the file comment) and encodes it.
/// @param[in] progress  receives the fits' events (never stage_done) and one stage_done event per handle count tried
///                      (stage "compress")
/// @throws Error::about_options for bad fit options; Error(InvalidArgument) if neither or both of bpvf and
///         target_error are set, or they are not positive, or no file fits the budget or reaches the target (the
///         message says what came closest); the fits' errors.
CompressResult compress_animation(const Animation& animation, const CompressOptions& options,
                                  const ProgressCallback& progress = {});

/// The rate–distortion curve: for each handle count, the best trial at each size (every combination of sparsity and
/// bit depths measured; the caller can keep the Pareto front). Errors are measured for every trial.
std::vector<CompressTrial> rate_distortion_sweep(const Animation& animation, const std::vector<int>& handle_counts,
                                                 const FitOptions& fit_options, const ProgressCallback& progress = {});

/// Whether a trial is on the Pareto front of the trials (no other is both smaller and more accurate).
std::vector<bool> pareto_front(const std::vector<CompressTrial>& trials);

}  // namespace hyperskin::io
