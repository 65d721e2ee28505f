// A problem's declared parameters: text in and out, their checks, and the round trip a saved
// model makes (every registered problem, rebuilt from its recorded text, is the same problem).

#include "xtfc/parameters.h"

#include <cmath>
#include <limits>
#include <map>
#include <string>

#include "gtest/gtest.h"
#include "problems/chain.h"
#include "problems/registry.h"
#include "xtfc/cli.h"

namespace xtfc {
namespace {

TEST(Parameters, NumbersReadBackExactly) {
  for (double x : {0.1, 1.0 / 3.0, 1e-300, -2.5, 6.02214076e23, 0.0}) {
    std::vector<double> back;
    std::string reason;
    ASSERT_TRUE(ParseNumbers(FormatNumber(x), 1, &back, &reason)) << reason;
    EXPECT_EQ(back[0], x);
  }
  EXPECT_EQ(FormatNumber(0.5), "0.5");
  const double v[] = {1, -0.25, 3};
  EXPECT_EQ(FormatNumbers(v, 3), "1,-0.25,3");
}

TEST(Parameters, ParseNumbersSaysWhatIsWrong) {
  std::vector<double> values;
  std::string reason;
  EXPECT_FALSE(ParseNumbers("", 1, &values, &reason));
  EXPECT_EQ(reason, "empty value");
  EXPECT_FALSE(ParseNumbers("1,", 2, &values, &reason));
  EXPECT_EQ(reason, "empty value after the last ','");
  EXPECT_FALSE(ParseNumbers("1,x", 2, &values, &reason));
  EXPECT_EQ(reason, "'x' is not a number");
  EXPECT_FALSE(ParseNumbers("1e999", 1, &values, &reason));
  EXPECT_EQ(reason, "'1e999' is not a number");
  EXPECT_FALSE(ParseNumbers("1,2", 3, &values, &reason));
  EXPECT_EQ(reason, "expected 3 values, got 2");
  EXPECT_FALSE(ParseNumbers("1 ,2", 2, &values, &reason));
}

TEST(Parameters, Checks) {
  EXPECT_EQ(Positive()(1e-300), "");
  EXPECT_EQ(Positive()(0.0), "must be positive and finite");
  EXPECT_EQ(NonNegative()(0.0), "");
  EXPECT_EQ(NonNegative()(-1e-300), "must be non-negative and finite");
  EXPECT_EQ(AnyNumber()(-1e300), "");
  EXPECT_EQ(AnyNumber()(std::nan("")), "must be finite");
  EXPECT_EQ(AnyNumber()(HUGE_VAL), "must be finite");
  EXPECT_EQ(InRange(1, 2)(2.5), "must be in [1, 2]");
  EXPECT_EQ(CheckSymmetricPositiveDefinite(Eigen::Matrix2d::Identity()), "");
  EXPECT_EQ(CheckSymmetricPositiveDefinite((Eigen::Matrix2d() << 1, 2, 0, 1).finished()),
            "must be symmetric");
  EXPECT_EQ(CheckSymmetricPositiveDefinite((Eigen::Matrix2d() << 1, 2, 2, 1).finished()),
            "must be positive definite");
  EXPECT_EQ(CheckSymmetricPositiveDefinite(Eigen::Matrix2d::Zero()), "must be positive definite");
}

struct Toy {
  double gain = 1.0;
  int count = 3;
  uint64_t seed = 7;
  Eigen::Matrix<double, 2, 3> matrix = Eigen::Matrix<double, 2, 3>::Zero();
  int redraws = 0;
  void DeclareParameters(ParameterList* p) {
    p->Number("gain", &gain, "A gain.", Positive());
    p->Integer("count", &count, "A count.", 1, 5);
    p->Seed("seed", &seed, "A seed.", [this] { ++redraws; });
    p->Numbers("matrix", &matrix, "Row-major.");
  }
};

TEST(Parameters, EachKindReadsAndWritesItsMember) {
  static_assert(HasParameters<Toy>::value, "Toy declares parameters");
  static_assert(!HasParameters<Chain<1>*>::value, "a pointer declares nothing");
  Toy toy;
  const ParameterList list = DeclaredParameters(&toy);
  ASSERT_EQ(list.parameters().size(), 4u);
  EXPECT_EQ(list.Find("nope"), nullptr);
  std::string reason;
  EXPECT_TRUE(list.Find("gain")->set("2.5", &reason)) << reason;
  EXPECT_EQ(toy.gain, 2.5);
  EXPECT_FALSE(list.Find("gain")->set("-1", &reason));
  EXPECT_EQ(reason, "must be positive and finite");
  EXPECT_EQ(toy.gain, 2.5);  // a rejected value leaves the member as it was

  EXPECT_TRUE(list.Find("count")->set("5", &reason));
  EXPECT_EQ(toy.count, 5);
  for (const char* bad : {"6", "0", "2.0", " 2", "", "99999999999"}) {
    EXPECT_FALSE(list.Find("count")->set(bad, &reason)) << bad;
  }
  EXPECT_EQ(reason, "must be an integer from 1 to 5, got '99999999999'");

  EXPECT_TRUE(list.Find("seed")->set("18446744073709551615", &reason));
  EXPECT_EQ(toy.seed, std::numeric_limits<uint64_t>::max());
  EXPECT_EQ(toy.redraws, 1);
  EXPECT_FALSE(list.Find("seed")->set("-1", &reason));
  EXPECT_FALSE(list.Find("seed")->set("18446744073709551616", &reason));
  EXPECT_EQ(toy.redraws, 1);
  EXPECT_EQ(list.Find("seed")->get(), "18446744073709551615");

  EXPECT_TRUE(list.Find("matrix")->set("1,2,3,4,5,6", &reason)) << reason;
  EXPECT_EQ(toy.matrix(0, 1), 2);
  EXPECT_EQ(toy.matrix(1, 0), 4);
  EXPECT_EQ(list.Find("matrix")->get(), "1,2,3,4,5,6");
  EXPECT_FALSE(list.Find("matrix")->set("1,2,3", &reason));
  EXPECT_EQ(reason, "expected 6 values, got 3");
}

TEST(ParametersDeathTest, ADeclarationIsCheckedOnFirstUse) {
  double x = 0;
  EXPECT_DEATH(
      {
        ParameterList list;
        list.Number("twice", &x, "");
        list.Number("twice", &x, "");
      },
      "declared twice");
  EXPECT_DEATH(
      {
        ParameterList list;
        list.Number("Bad-Name", &x, "");
      },
      "must start with a lower-case letter");
}

// What a saved model records reads back to the same problem, for every registered problem and
// for a user-style one (the chain).
template <typename Problem>
void ExpectRoundTrip(const Problem& problem) {
  const std::map<std::string, std::string> values = cli::ProblemParameterValues(problem);
  Problem rebuilt;
  std::string error;
  ASSERT_TRUE(cli::ProblemFromParameterValues(values, "p", {}, &rebuilt, &error)) << error;
  EXPECT_EQ(cli::ProblemParameterValues(rebuilt), values);
  EXPECT_EQ(rebuilt.domain.lower, problem.domain.lower);
  EXPECT_EQ(rebuilt.control_weight, problem.control_weight);
}

TEST(Parameters, EveryRegisteredProblemRoundTrips) {
  int problems = 0;
  cli::ForEachProblem([&](auto problem) {
    ExpectRoundTrip(problem);
    ++problems;
  });
  EXPECT_EQ(problems, 6);
  ExpectRoundTrip(Chain<3>());
}

TEST(Parameters, AChangedProblemRoundTripsExactly) {
  Pendulum pendulum;
  pendulum.mass = 1.0 / 3.0;
  pendulum.state_weight << 0.1, 7;
  pendulum.control_limits.type = ControlLimitType::kClip;
  pendulum.control_limits.lower[0] = -2.5;
  pendulum.control_limits.upper[0] = 3;
  ExpectRoundTrip(pendulum);
  const auto values = cli::ProblemParameterValues(pendulum);
  EXPECT_EQ(values.at("control_limit"), "clip");
  EXPECT_EQ(values.at("u_min"), "-2.5");
  Pendulum rebuilt;
  std::string error;
  ASSERT_TRUE(cli::ProblemFromParameterValues(values, "pendulum", {}, &rebuilt, &error));
  EXPECT_EQ(rebuilt.mass, 1.0 / 3.0);
  EXPECT_EQ(rebuilt.control_limits.upper[0], 3);

  // R's diagonal is an alias: the whole R is what is recorded.
  Detumbling body;
  const ParameterList list = DeclaredParameters(&body);
  ASSERT_TRUE(list.Find("r_diag")->set("1,2,3", &error)) << error;
  EXPECT_EQ(body.control_weight(1, 1), 2);
  const auto body_values = cli::ProblemParameterValues(body);
  EXPECT_EQ(body_values.count("r_diag"), 0u);
  EXPECT_EQ(body_values.at("control_weight"), "1,0,0,0,2,0,0,0,3");
  ExpectRoundTrip(body);
  // A new inertia updates its inverse.
  ASSERT_TRUE(list.Find("inertia")->set("2,0,0,0,4,0,0,0,8", &error)) << error;
  EXPECT_EQ(body.inertia_inverse(2, 2), 0.125);

  ExactFamily6 family;
  const Eigen::MatrixXd p0 = family.p0;
  ASSERT_TRUE(DeclaredParameters(&family).Find("family_seed")->set("2", &error));
  EXPECT_NE(family.p0, p0);
  ExpectRoundTrip(family);
}

TEST(Parameters, AModelFileSetsNothingElse) {
  DoubleIntegrator problem;
  std::string error;
  EXPECT_FALSE(cli::ProblemFromParameterValues({{"out", "/tmp/x"}}, "double_integrator", {},
                                               &problem, &error));
  EXPECT_EQ(error, "'out' is not a parameter of the double_integrator problem");
  EXPECT_FALSE(cli::ProblemFromParameterValues({{"state_weight", "-1"}}, "double_integrator", {},
                                               &problem, &error));
  EXPECT_EQ(error, "--state_weight: must be positive and finite");
  EXPECT_FALSE(cli::ProblemFromParameterValues({{"u_max", "0"}}, "double_integrator", {},
                                               &problem, &error));
  EXPECT_NE(error.find("--u_min/--u_max"), std::string::npos) << error;
  // Empty values (older files' unset flags) are not given; tolerated names are skipped.
  const auto tolerate = [](const std::string& name, const std::string&) { return name == "mass"; };
  ASSERT_TRUE(cli::ProblemFromParameterValues(
      {{"state_weight", "2"}, {"mass", "1"}, {"control_weight", ""}}, "double_integrator",
      tolerate, &problem, &error))
      << error;
  EXPECT_EQ(problem.state_weight, 2);
  EXPECT_EQ(problem.control_weight(0, 0), 0.5);
}

TEST(Parameters, TheChainAcceptsOnlyItsOwnLength) {
  Chain<3> chain;
  std::string error;
  EXPECT_TRUE(cli::ProblemFromParameterValues({{"oscillators", "3"}}, "chain", {}, &chain,
                                              &error));
  EXPECT_FALSE(cli::ProblemFromParameterValues({{"oscillators", "4"}}, "chain", {}, &chain,
                                               &error));
  EXPECT_EQ(error, "--oscillators: this chain has 3 oscillators, got '4'");
}

}  // namespace
}  // namespace xtfc
