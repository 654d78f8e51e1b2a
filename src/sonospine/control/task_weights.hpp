#pragma once
// The task weights of W in eq. (10), in the order posture, position,
// orientation, force. The named sets are the published ones; every place that
// needs one of them uses these names.

namespace sonospine::control {

struct TaskWeights {
  // The defaults are the phantom's set.
  double posture = 0.1, position = 1.0, orientation = 1.5, force = 2.0;

  /// [0.1, 1, 1.5, 2]: the phantom.
  static constexpr TaskWeights phantom() { return TaskWeights{}; }
  /// [0.1, 1, 1.5, 5]: human subjects (the force task weighs more).
  static constexpr TaskWeights human() {
    TaskWeights w;
    w.force = 5.0;
    return w;
  }
};

}  // namespace sonospine::control
