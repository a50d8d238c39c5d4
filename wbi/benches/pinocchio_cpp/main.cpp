// Pinocchio's C++ timings on the same 23-DoF floating-base iCub and the same state as
// `model_bench`, for the like-for-like comparison of docs/benchmarks.md. Built from the
// headers of the PyPI `pin` wheel for generic x86-64 by ../pinocchio_compare.sh.
// Prints one JSON object name -> median µs per call (51 batches of 500 calls).
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/center-of-mass.hpp>
#include <pinocchio/algorithm/centroidal.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/model.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/serialization.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

namespace pin = pinocchio;

template <class F> static double median_us(F f) {
  for (int i = 0; i < 2000; ++i) f();
  const int per_batch = 500;
  std::vector<double> s;
  for (int b = 0; b < 51; ++b) {
    auto t = std::chrono::steady_clock::now();
    for (int i = 0; i < per_batch; ++i) f();
    std::chrono::duration<double, std::micro> d = std::chrono::steady_clock::now() - t;
    s.push_back(d.count() / per_batch);
  }
  std::sort(s.begin(), s.end());
  return s[s.size() / 2];
}

int main(int argc, char **argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s model.txt (a reduced model saved by pinocchio_model.py)\n", argv[0]);
    return 2;
  }
  // The URDF parser's headers (urdfdom_headers) are not in the wheel: the Python side builds
  // the reduced model from icub-models' URDF and saves it with Pinocchio's own serialization.
  pin::Model m;
  m.loadFromText(argv[1]);
  pin::Data d(m);
  // The state of model_bench: base rotated about (0.3, 0.5, 0.8) by 0.7 rad at (0.1, -0.2, 0.6),
  // joint i at 0.1 i - 1, velocity entry i at 0.05 i - 0.5, acceleration entry i at 0.03 i.
  Eigen::VectorXd q = pin::neutral(m);
  Eigen::Quaterniond quat(Eigen::AngleAxisd(0.7, Eigen::Vector3d(0.3, 0.5, 0.8).normalized()));
  q.head<3>() << 0.1, -0.2, 0.6;
  q.segment<4>(3) = quat.coeffs();
  for (int i = 7; i < m.nq; ++i) q[i] = 0.1 * (i - 7) - 1.0;
  Eigen::VectorXd v(m.nv), a(m.nv);
  for (int i = 0; i < m.nv; ++i) {
    v[i] = 0.05 * i - 0.5;
    a[i] = 0.03 * i;
  }
  const pin::FrameIndex fid = m.getFrameId("l_sole");
  Eigen::Matrix<double, 6, Eigen::Dynamic> J = Eigen::Matrix<double, 6, Eigen::Dynamic>::Zero(6, m.nv);
  Eigen::VectorXd tau = pin::rnea(m, d, q, v, a);
  volatile double sink = 0;
  auto keep = [&](double x) { sink = sink + x; };
  std::vector<std::pair<std::string, double>> r;
  r.emplace_back("rnea", median_us([&] { keep(pin::rnea(m, d, q, v, a)[0]); }));
  r.emplace_back("crba", median_us([&] { keep(pin::crba(m, d, q, pin::Convention::WORLD)(0, 0)); }));
  r.emplace_back("crba_local", median_us([&] { keep(pin::crba(m, d, q, pin::Convention::LOCAL)(0, 0)); }));
  r.emplace_back("fk_all", median_us([&] {
                   pin::forwardKinematics(m, d, q);
                   pin::updateFramePlacements(m, d);
                   keep(d.oMf.back().translation()[0]);
                 }));
  r.emplace_back("jacobian_with_fk", median_us([&] {
                   pin::computeFrameJacobian(m, d, q, fid, pin::LOCAL_WORLD_ALIGNED, J);
                   keep(J(0, 6));
                 }));
  r.emplace_back("com_jacobian", median_us([&] { keep(pin::jacobianCenterOfMass(m, d, q, false)(0, 6)); }));
  r.emplace_back("cmm", median_us([&] { keep(pin::computeCentroidalMap(m, d, q)(0, 6)); }));
  r.emplace_back("aba", median_us([&] { keep(pin::aba(m, d, q, v, tau, pin::Convention::WORLD)[0]); }));
  r.emplace_back("aba_local", median_us([&] { keep(pin::aba(m, d, q, v, tau, pin::Convention::LOCAL)[0]); }));
  std::printf("{");
  for (size_t i = 0; i < r.size(); ++i) std::printf("%s\"%s\": %.4f", i ? ", " : "", r[i].first.c_str(), r[i].second);
  std::printf(", \"nv\": %d, \"frames\": %zu}\n", m.nv, m.frames.size());
  return 0;
}
