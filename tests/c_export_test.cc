// The exported C controller, compiled as the issue asks (cc -std=c99 -Wall -Wextra -Werror
// -pedantic), loaded with dlopen and compared with the library: V and u on random states inside
// and outside the training box, the box flag, and closed-loop trajectories through it.
#include "xtfc/c_export.h"

#include <dlfcn.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>

#include "tests/test_problems.h"
#include "xtfc/policy.h"
#include "xtfc/simulation.h"

namespace xtfc {
namespace {

namespace fs = std::filesystem;

using PolicyFn = int (*)(const double*, double*, double*);
using PolicyFnF = int (*)(const float*, float*, float*);

// The bounds: relative to the scale of V (and of u) over the states checked.
constexpr double kDoubleTolerance = 1e-12;
constexpr double kFloatTolerance = 1e-5;

class Compiled {
 public:
  // Writes code (and hook_source, if any) to a fresh directory, compiles a shared object.
  Compiled(const CExport& code, const std::string& prefix, const std::string& hook_source,
           const std::string& name) {
    dir_ = fs::path(::testing::TempDir()) / ("xtfc_c_export_" + name);
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    std::ofstream(dir_ / (prefix + ".h")) << code.header;
    std::ofstream(dir_ / (prefix + ".c")) << code.source;
    std::string sources = (dir_ / (prefix + ".c")).string();
    if (!hook_source.empty()) {
      std::ofstream(dir_ / "hook.c") << "#include \"" << prefix << ".h\"\n" << hook_source;
      sources += " " + (dir_ / "hook.c").string();
    }
    const std::string command = std::string(XTFC_C_COMPILER) +
                                " -std=c99 -Wall -Wextra -Werror -pedantic -O2 -fPIC -shared -o " +
                                (dir_ / "policy.so").string() + " " + sources + " -lm 2> " +
                                (dir_ / "cc.log").string();
    compiled_ = std::system(command.c_str()) == 0;
    if (!compiled_) {
      std::ifstream log(dir_ / "cc.log");
      log_.assign(std::istreambuf_iterator<char>(log), std::istreambuf_iterator<char>());
      return;
    }
    handle_ = dlopen((dir_ / "policy.so").c_str(), RTLD_NOW | RTLD_LOCAL);
    if (handle_ == nullptr) log_ = dlerror();
    if (handle_ != nullptr) {
      policy_ = reinterpret_cast<PolicyFn>(dlsym(handle_, (prefix + "_policy").c_str()));
      policyf_ = reinterpret_cast<PolicyFnF>(dlsym(handle_, (prefix + "_policyf").c_str()));
    }
  }
  ~Compiled() {
    if (handle_ != nullptr) dlclose(handle_);
  }
  bool ok() const { return compiled_ && policy_ != nullptr && policyf_ != nullptr; }
  const std::string& log() const { return log_; }
  PolicyFn policy() const { return policy_; }
  PolicyFnF policyf() const { return policyf_; }

 private:
  fs::path dir_;
  bool compiled_ = false;
  std::string log_;
  void* handle_ = nullptr;
  PolicyFn policy_ = nullptr;
  PolicyFnF policyf_ = nullptr;
};

template <typename Problem>
ValueModel Model(const Problem& problem, Activation activation, int num_hidden) {
  constexpr int n = Problem::kNumStates;
  ValueModelOptions options;
  options.num_hidden = num_hidden;
  options.activation = activation;
  ValueModel model(options, internal::InputScale(problem.domain.lower, problem.domain.upper));
  std::mt19937_64 engine(5);
  std::normal_distribution<double> normal(0.0, 1.0);
  for (int j = 0; j < num_hidden; ++j) (*model.mutable_beta())[j] = normal(engine);
  const Eigen::MatrixXd p = Eigen::MatrixXd::Random(n, n);
  model.set_quadratic(p * p.transpose() + Eigen::MatrixXd::Identity(n, n));
  return model;
}

template <typename Problem>
void ExpectExportMatches(const Problem& problem, const ValueModel& model, const std::string& name,
                         const std::string& hook_source = "",
                         InputMatrixExport input_matrix = InputMatrixExport::kAuto) {
  constexpr int n = Problem::kNumStates;
  constexpr int m = Problem::kNumControls;
  CExportOptions options;
  options.prefix = "ctl_" + name;
  options.input_matrix = input_matrix;
  CExport code;
  std::string error;
  ASSERT_TRUE(ExportC(problem, model, problem.domain.lower, problem.domain.upper, options, &code,
                      &error))
      << error;
  EXPECT_EQ(code.input_matrix_hook, !hook_source.empty());
  const Compiled compiled(code, options.prefix, hook_source, name);
  ASSERT_TRUE(compiled.ok()) << compiled.log();

  const Policy<Problem> policy(problem, model);
  // Inside the box, and up to twice its size: the flag must tell them apart.
  const PointMatrix points = testing::RandomPoints(problem, 400, 3) * 2.0;
  double v_scale = 0, u_scale = 0;
  for (int s = 0; s < points.rows(); ++s) {
    double u[m];
    v_scale = std::max(v_scale, std::abs(policy.Evaluate(points.row(s).data(), u)));
    for (int k = 0; k < m; ++k) u_scale = std::max(u_scale, std::abs(u[k]));
  }
  int inside = 0;
  for (int s = 0; s < points.rows(); ++s) {
    const double* x = points.row(s).data();
    double u[m], uc[m], vc = 0;
    const double v = policy.Evaluate(x, u);
    const bool in_box = ((points.row(s).transpose().array() >= problem.domain.lower.array()) &&
                         (points.row(s).transpose().array() <= problem.domain.upper.array()))
                            .all();
    inside += in_box;
    EXPECT_EQ(compiled.policy()(x, uc, &vc), in_box ? 0 : 1);
    EXPECT_NEAR(vc, v, kDoubleTolerance * v_scale);
    for (int k = 0; k < m; ++k) EXPECT_NEAR(uc[k], u[k], kDoubleTolerance * u_scale);
    float xf[n], uf[m], vf = 0;
    for (int i = 0; i < n; ++i) xf[i] = static_cast<float>(x[i]);
    // The float state itself is rounded; compare against the library at that state.
    double xr[n], ur[m];
    for (int i = 0; i < n; ++i) xr[i] = xf[i];
    const double vr = policy.Evaluate(xr, ur);
    EXPECT_EQ(compiled.policyf()(xf, uf, &vf), in_box ? 0 : 1);
    EXPECT_NEAR(vf, vr, kFloatTolerance * v_scale);
    for (int k = 0; k < m; ++k) EXPECT_NEAR(uf[k], ur[k], kFloatTolerance * u_scale);
  }
  EXPECT_GT(inside, 10);
  EXPECT_LT(inside, points.rows());
  // value may be NULL; a NaN state is outside.
  double u[m];
  EXPECT_EQ(compiled.policy()(points.row(0).data(), u, nullptr) >= 0, true);
  double bad[n], vbad = 0;
  std::fill(bad, bad + n, 0.0);
  bad[0] = std::nan("");
  EXPECT_EQ(compiled.policy()(bad, u, &vbad), 1);
  EXPECT_TRUE(std::isnan(vbad));
  // Far away exp's argument is clamped, which must not show: sigma has saturated long before.
  for (double far : {1e2, 1e5, 1e8}) {
    for (int s = 0; s < 20; ++s) {
      Eigen::Matrix<double, n, 1> x = points.row(s).transpose() * far;
      double ul[m], uc[m], vc = 0;
      const double v = policy.Evaluate(x.data(), ul);
      EXPECT_EQ(compiled.policy()(x.data(), uc, &vc), 1);
      EXPECT_NEAR(vc, v, kDoubleTolerance * std::max(v_scale, std::abs(v))) << far;
      Eigen::Matrix<float, n, 1> xf = x.template cast<float>();
      float uf[m], vf = 0;
      const Eigen::Matrix<double, n, 1> xr = xf.template cast<double>();
      const double vr = policy.Evaluate(xr.data(), ul);
      compiled.policyf()(xf.data(), uf, &vf);
      EXPECT_NEAR(vf, vr, kFloatTolerance * std::max(v_scale, std::abs(vr))) << far;
    }
  }

  // The closed loop through the exported function is the library's closed loop.
  std::vector<double> t;
  for (int k = 0; k <= 200; ++k) t.push_back(0.05 * k);
  const Eigen::VectorXd x0 = 0.8 * problem.domain.upper;
  auto exported = [&](const double* x, double* uu) { compiled.policy()(x, uu, nullptr); };
  auto library = [&](const double* x, double* uu) { policy.Evaluate(x, uu); };
  const Trajectory a = SimulateOnMesh(problem, exported, x0.data(), t, 4);
  const Trajectory b = SimulateOnMesh(problem, library, x0.data(), t, 4);
  ASSERT_EQ(a.x.size(), b.x.size());
  double x_scale = 1;
  for (double v : b.x) x_scale = std::max(x_scale, std::abs(v));
  for (size_t i = 0; i < a.x.size(); ++i) ASSERT_NEAR(a.x[i], b.x[i], 1e-10 * x_scale) << i;
}

TEST(ExportC, DoubleIntegratorConstantB) {
  const DoubleIntegrator problem;
  ExpectExportMatches(problem, Model(problem, Activation::kSwish, 100), "di");
}

TEST(ExportC, ClippedAndTanhLimits) {
  Pendulum clipped;
  ExpectExportMatches(clipped, Model(clipped, Activation::kSwish, 70), "pc");
  Pendulum smooth;
  smooth.control_limits.type = ControlLimitType::kTanh;
  ExpectExportMatches(smooth, Model(smooth, Activation::kTanh, 70), "pt");
}

TEST(ExportC, ThreeControlsAndNonDiagonalR) {
  Detumbling problem;
  problem.control_weight << 2, 0.5, 0, 0.5, 1, 0.2, 0, 0.2, 1.5;
  ExpectExportMatches(problem, Model(problem, Activation::kSwish, 130), "dq");
}

// Problem 2's B = (0, x1) depends on the state: the user supplies it.
constexpr char kNonlinearHook[] =
    "void ctl_nl_input_matrix(const double x[2], double b[2]) { b[0] = 0; b[1] = x[0]; }\n"
    "void ctl_nl_input_matrixf(const float x[2], float b[2]) { b[0] = 0; b[1] = x[0]; }\n";

TEST(ExportC, StateDependentBThroughTheHook) {
  Nonlinear problem;
  problem.control_limits.type = ControlLimitType::kClip;
  problem.control_limits.lower << -0.3;
  problem.control_limits.upper << 0.5;
  ExpectExportMatches(problem, Model(problem, Activation::kSwish, 100), "nl", kNonlinearHook);
  // A hook can be asked for where B is constant too.
  const DoubleIntegrator di;
  ExpectExportMatches(di, Model(di, Activation::kSwish, 50), "dh",
                      "void ctl_dh_input_matrix(const double x[2], double b[2]) "
                      "{ (void)x; b[0] = 0; b[1] = 1; }\n"
                      "void ctl_dh_input_matrixf(const float x[2], float b[2]) "
                      "{ (void)x; b[0] = 0; b[1] = 1; }\n",
                      InputMatrixExport::kHook);
}

TEST(ExportC, RejectsBadInput) {
  const Nonlinear problem;
  const ValueModel model = Model(problem, Activation::kSwish, 10);
  CExport code;
  std::string error;
  CExportOptions options;
  options.input_matrix = InputMatrixExport::kConstant;
  EXPECT_FALSE(ExportC(problem, model, problem.domain.lower, problem.domain.upper, options, &code,
                       &error));
  EXPECT_NE(error.find("not constant"), std::string::npos) << error;
  for (const char* prefix : {"", "1abc", "a-b", "a b"}) {
    options = CExportOptions();
    options.prefix = prefix;
    EXPECT_FALSE(options.IsValid(&error)) << prefix;
    EXPECT_NE(error.find("prefix"), std::string::npos);
  }
  options = CExportOptions();
  options.description = "a */ b";
  EXPECT_FALSE(options.IsValid(&error));
  ValueModel broken = model;
  (*broken.mutable_beta())[3] = std::nan("");
  options = CExportOptions();
  EXPECT_FALSE(ExportC(problem, broken, problem.domain.lower, problem.domain.upper, options, &code,
                       &error));
  EXPECT_NE(error.find("non-finite"), std::string::npos) << error;
  // Finite weights whose V overflows in the box (out at its corners, features ~100).
  ValueModel overflowing = model;
  overflowing.mutable_beta()->setConstant(1e308);
  EXPECT_FALSE(ExportC(problem, overflowing, 100 * problem.domain.lower,
                       100 * problem.domain.upper, options, &code, &error));
  EXPECT_NE(error.find("non-finite in its training box"), std::string::npos) << error;
}

}  // namespace
}  // namespace xtfc
