#include "sonospine/imaging/transform_repository.hpp"

#include <Eigen/LU>
#include <cctype>
#include <deque>
#include <set>

namespace sonospine::imaging {

std::optional<std::pair<std::string, std::string>> splitTransformName(const std::string& name) {
  for (std::size_t i = 1; i + 2 < name.size(); ++i) {
    if (name[i] != 'T' || name[i + 1] != 'o') continue;
    const auto next = static_cast<unsigned char>(name[i + 2]);
    if (std::isupper(next) || std::isdigit(next)) return std::make_pair(name.substr(0, i), name.substr(i + 2));
  }
  return std::nullopt;
}

void TransformRepository::set(const std::string& from, const std::string& to, const Eigen::Matrix4d& m, bool valid) {
  for (Link& l : links_)
    if ((l.from == from && l.to == to) || (l.from == to && l.to == from)) {
      l = Link{from, to, m, valid};
      return;
    }
  links_.push_back(Link{from, to, m, valid});
}

std::optional<Eigen::Matrix4d> TransformRepository::chain(const std::string& from, const std::string& to, bool valid_only) const {
  if (from == to) return Eigen::Matrix4d::Identity();
  // Breadth-first over the frames; each entry holds from -> frame.
  std::map<std::string, Eigen::Matrix4d> reached{{from, Eigen::Matrix4d::Identity()}};
  std::deque<std::string> queue{from};
  while (!queue.empty()) {
    const std::string at = queue.front();
    queue.pop_front();
    const Eigen::Matrix4d from_at = reached.at(at);
    for (const Link& l : links_) {
      if (valid_only && !l.valid) continue;
      const bool forwards = l.from == at;
      if (!forwards && l.to != at) continue;
      const std::string& next = forwards ? l.to : l.from;
      if (reached.count(next)) continue;
      const Eigen::Matrix4d step = forwards ? l.m : Eigen::Matrix4d(l.m.inverse());
      reached[next] = step * from_at;
      if (next == to) return reached[next];
      queue.push_back(next);
    }
  }
  return std::nullopt;
}

std::optional<Eigen::Matrix4d> TransformRepository::find(const std::string& from, const std::string& to) const {
  return chain(from, to, true);
}

Eigen::Matrix4d TransformRepository::get(const std::string& from, const std::string& to) const {
  if (auto m = chain(from, to, true)) return *m;
  const bool through_invalid = chain(from, to, false).has_value();
  throw TransformChainError("no chain of transforms from " + from + " to " + to +
                            (through_invalid ? " (one exists only through an INVALID transform)" : "") +
                            "; known: " + describe());
}

std::string TransformRepository::describe() const {
  std::string out;
  for (const Link& l : links_) out += (out.empty() ? "" : ", ") + l.from + "To" + l.to + (l.valid ? "" : " (INVALID)");
  return out.empty() ? "none" : out;
}

}  // namespace sonospine::imaging
