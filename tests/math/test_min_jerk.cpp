// The point-to-point profiles against their boundary conditions and finite
// differences.
#include <gtest/gtest.h>

#include "sonospine/math/min_jerk.hpp"

namespace sonospine::math {
namespace {

TEST(MinJerk, StartsAtTheGivenSpeedAndEndsAtRest) {
  for (double sigma : {0.0, 0.3, 0.6, 1.0}) {
    const double h = 1e-5;
    EXPECT_NEAR(minJerkFrom(0.0, sigma).s, 0.0, 1e-15);
    EXPECT_NEAR(minJerkFrom(1.0, sigma).s, 1.0, 1e-12);
    EXPECT_NEAR(minJerkFrom(0.0, sigma).ds, sigma, 1e-12);
    EXPECT_NEAR(minJerkFrom(1.0, sigma).ds, 0.0, 1e-12);
    // Zero acceleration at both ends (central differences of ds).
    EXPECT_NEAR((minJerkFrom(2 * h, sigma).ds - minJerkFrom(0.0, sigma).ds) / (2 * h), 0.0, 1e-3);
    EXPECT_NEAR((minJerkFrom(1.0, sigma).ds - minJerkFrom(1.0 - 2 * h, sigma).ds) / (2 * h), 0.0, 1e-3);
    double last = 0.0;
    for (double u = 0.01; u < 1.0; u += 0.01) {
      const MinJerk m = minJerkFrom(u, sigma);
      EXPECT_NEAR(m.ds, (minJerkFrom(u + h, sigma).s - minJerkFrom(u - h, sigma).s) / (2 * h), 1e-7) << sigma << " " << u;
      EXPECT_GE(m.s, last) << "monotonic, sigma " << sigma;
      last = m.s;
    }
  }
}

TEST(MinJerk, FromRestIsTheMinimumJerkProfile) {
  for (double u = 0.0; u <= 1.0; u += 0.05) {
    EXPECT_NEAR(minJerkFrom(u, 0.0).s, minJerk(u).s, 1e-14);
    EXPECT_NEAR(minJerkFrom(u, 0.0).ds, minJerk(u).ds, 1e-13);
  }
}

}  // namespace
}  // namespace sonospine::math
