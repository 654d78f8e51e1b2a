#pragma once
// Named coordinate-frame transforms and the chains between them, as a PLUS
// tracked frame and device-set configuration define them: `ProbeToTracker`
// maps points in the Probe frame to points in the Tracker frame. A transform
// between any two frames is composed along a chain of known links, each used
// forwards or inverted (PLUS's transform repository does the same).
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

namespace sonospine::imaging {

/// No chain of usable links between two frames. what() names both frames and the known links.
class TransformChainError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// "ProbeToTracker" -> {"Probe", "Tracker"}: split at the first "To" that is
/// neither at the start nor at the end and is followed by an upper-case
/// letter or a digit ("ToolToTracker" -> {"Tool", "Tracker"}). None when the
/// name has no such "To".
std::optional<std::pair<std::string, std::string>> splitTransformName(const std::string& name);

class TransformRepository {
 public:
  /// Adds (or replaces) `from` -> `to`. A link that is not `valid` (status
  /// INVALID in a recording) is known but never used in a chain.
  void set(const std::string& from, const std::string& to, const Eigen::Matrix4d& from_to_to, bool valid = true);

  /// `from` -> `to` along the shortest chain of valid links (identity when the
  /// frames are the same); none when there is no such chain.
  std::optional<Eigen::Matrix4d> find(const std::string& from, const std::string& to) const;
  /// Whether any chain joins the frames, through invalid links too.
  bool connects(const std::string& from, const std::string& to) const { return chain(from, to, false).has_value(); }
  /// As find(); throws TransformChainError when there is no chain, saying
  /// whether one exists through invalid links.
  Eigen::Matrix4d get(const std::string& from, const std::string& to) const;

  /// The links as "AToB" names, "(INVALID)" after the unusable ones.
  std::string describe() const;

 private:
  struct Link {
    std::string from, to;
    Eigen::Matrix4d m;
    bool valid;
  };
  std::optional<Eigen::Matrix4d> chain(const std::string& from, const std::string& to, bool valid_only) const;
  std::vector<Link> links_;
};

}  // namespace sonospine::imaging
