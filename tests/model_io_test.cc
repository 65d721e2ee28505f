#include "xtfc/model_io.h"

#include <unistd.h>

#include <cctype>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <vector>

#include "tests/test_problems.h"

namespace xtfc {
namespace {

namespace fs = std::filesystem;

class ModelIoTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("xtfc_model_io_" + std::to_string(getpid()));
    fs::create_directories(dir_);
    const DoubleIntegrator problem;
    saved_.problem = "double_integrator";
    saved_.problem_parameters = {{"state_weight", "0.5"}};
    saved_.training_settings = {{"num_hidden", "20"}};
    saved_.domain_lower = problem.domain.lower;
    saved_.domain_upper = problem.domain.upper;
    saved_.num_controls = 1;
    saved_.model = testing::RandomModel(problem, 20, 3);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string Path(const char* name) const { return (dir_ / name).string(); }
  void Write(const char* name, const std::string& text) const { std::ofstream(Path(name)) << text; }
  std::string Read(const char* name) const {
    std::ifstream in(Path(name));
    return std::string(std::istreambuf_iterator<char>(in), {});
  }

  fs::path dir_;
  SavedModel saved_;
};

// Round trip: the loaded model is the saved one bit for bit (17 significant digits).
TEST_F(ModelIoTest, RoundTrip) {
  std::string error;
  ASSERT_TRUE(SaveModel(Path("m.json"), saved_, &error)) << error;
  SavedModel loaded;
  ASSERT_TRUE(LoadModel(Path("m.json"), &loaded, &error)) << error;
  EXPECT_EQ(loaded.problem, "double_integrator");
  EXPECT_EQ(loaded.problem_parameters, saved_.problem_parameters);
  EXPECT_EQ(loaded.training_settings, saved_.training_settings);
  EXPECT_EQ(loaded.model.weights(), saved_.model.weights());
  EXPECT_EQ(loaded.model.biases(), saved_.model.biases());
  EXPECT_EQ(loaded.model.beta(), saved_.model.beta());
  const double x[2] = {0.3, -0.8};
  EXPECT_EQ(loaded.model.Value(x), saved_.model.Value(x));
  EXPECT_EQ(loaded.num_controls, 1);
  // No temporary left behind.
  EXPECT_EQ(std::distance(fs::directory_iterator(dir_), fs::directory_iterator()), 1);
}

TEST_F(ModelIoTest, RejectsBadFiles) {
  std::string error;
  ASSERT_TRUE(SaveModel(Path("m.json"), saved_, &error));
  const std::string good = Read("m.json");
  SavedModel loaded;
  auto expect_error = [&](const std::string& text, const std::string& words) {
    Write("bad.json", text);
    EXPECT_FALSE(LoadModel(Path("bad.json"), &loaded, &error)) << words;
    EXPECT_NE(error.find(words), std::string::npos) << error;
  };
  expect_error(good.substr(0, good.size() / 2), "not valid JSON");
  expect_error("", "not valid JSON");
  expect_error("[1, 2]", "not valid JSON");
  auto edit = [&](const std::string& from, const std::string& to) {
    std::string text = good;
    const size_t at = text.find(from);
    EXPECT_NE(at, std::string::npos) << from;
    return text.replace(at, from.size(), to);
  };
  expect_error(edit("\"format_version\": 1", "\"format_version\": 7"), "format_version 7");
  expect_error(edit("\"num_hidden\": 20", "\"num_hidden\": 21"), "weights");
  expect_error(edit("\"num_states\": 2", "\"num_states\": 3"), "'weights' must be 20 rows of 3");
  // Sizes that would allocate before any check: refused from the header alone.
  expect_error(edit("\"num_states\": 2", "\"num_states\": 2147483647"), "at most 4096");
  expect_error(edit("\"num_states\": 2", "\"num_states\": 4294967298"), "positive integer");
  expect_error(edit("\"num_hidden\": 20", "\"num_hidden\": 2147483647"), "'weights' must be");
  expect_error(edit("\"activation\": \"swish\"", "\"activation\": \"relu\""), "activation");
  expect_error(edit("\"beta\": [", "\"beta\": [\"x\","), "beta");
  // 2^32 + 1 is not 1.
  expect_error(edit("\"format_version\": 1", "\"format_version\": 4294967297"),
               "format_version 4294967297");
  EXPECT_FALSE(LoadModel(Path("missing.json"), &loaded, &error));
  EXPECT_NE(error.find("cannot open"), std::string::npos);
  std::filesystem::create_directories(Path("a_directory"));
  EXPECT_FALSE(LoadModel(Path("a_directory"), &loaded, &error));
  EXPECT_NE(error.find("is a directory"), std::string::npos) << error;
}

// A seeded mutation test of the loader: 3000 corruptions of a good file (numbers swapped for
// extreme or ill-typed values, spans deleted or repeated, bytes changed) either load into a
// consistent model or are refused with a reason. None may crash, hang or allocate past the file.
TEST_F(ModelIoTest, MutantsLoadOrAreRefused) {
  std::string error;
  ASSERT_TRUE(SaveModel(Path("m.json"), saved_, &error));
  const std::string good = Read("m.json");
  std::vector<std::pair<size_t, size_t>> numbers;  // [begin, end) of each number token
  for (size_t i = 0; i < good.size();) {
    if ((std::isdigit(static_cast<unsigned char>(good[i])) || good[i] == '-') &&
        (i == 0 || !std::isalnum(static_cast<unsigned char>(good[i - 1])))) {
      size_t end = i + 1;
      while (end < good.size() && std::strchr("0123456789.eE+-", good[end]) != nullptr) ++end;
      numbers.emplace_back(i, end);
      i = end;
    } else {
      ++i;
    }
  }
  ASSERT_GT(numbers.size(), 60u);
  const std::vector<std::string> values = {
      "2147483647", "4294967297", "18446744073709551615", "-1", "0", "1e308", "-1e308", "1e999",
      "NaN", "\"x\"", "[]", "{}", "null", "true", "3.5", "[1, 2]", "-0"};
  const std::string junk = "[]{},:\"0123456789-e.";
  std::mt19937_64 rng(20261217);
  auto pick = [&](size_t count) { return static_cast<size_t>(rng() % count); };
  int loaded_count = 0;
  for (int mutant = 0; mutant < 3000; ++mutant) {
    std::string text = good;
    const int edits = 1 + static_cast<int>(pick(3));
    for (int e = 0; e < edits && !text.empty(); ++e) {
      switch (pick(5)) {
        case 0: {  // a number swapped (positions of the good file; later edits may shift them)
          const auto [begin, end] = numbers[pick(numbers.size())];
          if (end <= text.size()) text.replace(begin, end - begin, values[pick(values.size())]);
          break;
        }
        case 1: {
          const size_t at = pick(text.size());
          text.erase(at, 1 + pick(20));
          break;
        }
        case 2: {
          const size_t at = pick(text.size());
          text.insert(at, text.substr(at, 1 + pick(40)));
          break;
        }
        case 3:
          text[pick(text.size())] = junk[pick(junk.size())];
          break;
        default:
          text.insert(pick(text.size() + 1), 1, junk[pick(junk.size())]);
      }
    }
    Write("mutant.json", text);
    SavedModel loaded;
    if (!LoadModel(Path("mutant.json"), &loaded, &error)) {
      EXPECT_FALSE(error.empty()) << "mutant " << mutant;
      continue;
    }
    ++loaded_count;
    const ValueModel& model = loaded.model;
    ASSERT_GE(model.num_states(), 1) << "mutant " << mutant;
    ASSERT_LE(model.num_states(), kMaxModelStates) << "mutant " << mutant;
    ASSERT_EQ(model.weights().rows(), model.num_hidden()) << "mutant " << mutant;
    ASSERT_EQ(model.weights().cols(), model.num_states()) << "mutant " << mutant;
    ASSERT_EQ(model.beta().size(), model.num_hidden()) << "mutant " << mutant;
    ASSERT_EQ(loaded.domain_lower.size(), model.num_states()) << "mutant " << mutant;
    // V(0) = eta(0) - eta(0) = 0 by construction, unless a weight as large as 1e308 (finite, so
    // accepted) overflows eta.
    const std::vector<double> zero(model.num_states(), 0.0);
    const double value = model.Value(zero.data());
    EXPECT_TRUE(value == 0 || !std::isfinite(value)) << "mutant " << mutant << ": " << value;
  }
  // Most corruptions are refused; some (a changed digit of a weight) are still valid models.
  EXPECT_GT(loaded_count, 0);
  EXPECT_LT(loaded_count, 3000);
  RecordProperty("loaded", loaded_count);
}

TEST_F(ModelIoTest, UnwritablePathFailsCleanly) {
  std::string error;
  EXPECT_FALSE(SaveModel(Path("no/such/dir/m.json"), saved_, &error));
  EXPECT_NE(error.find("cannot write"), std::string::npos) << error;
}

// The Hessian constraint's quadratic part and the training box survive the round trip; a
// Hessian-constrained file without its quadratic part is refused, and one without a training box
// (written before it existed) loads it as the domain.
TEST_F(ModelIoTest, QuadraticAndTrainingBox) {
  ValueModelOptions options;  // the default Hessian constraint
  options.num_hidden = 10;
  saved_.model = ValueModel(options, Eigen::Vector2d(1, 1));
  Eigen::Matrix2d p;
  p << 1.5, 0.25, 0.25, 0.75;
  saved_.model.set_quadratic(p);
  saved_.training_lower = Eigen::Vector2d(-1.5, -2);
  saved_.training_upper = Eigen::Vector2d(1.25, 2);
  std::string error;
  ASSERT_TRUE(SaveModel(Path("q.json"), saved_, &error)) << error;
  SavedModel loaded;
  ASSERT_TRUE(LoadModel(Path("q.json"), &loaded, &error)) << error;
  EXPECT_EQ(loaded.model.quadratic(), saved_.model.quadratic());
  EXPECT_EQ(loaded.training_lower, saved_.training_lower);
  EXPECT_EQ(loaded.training_upper, saved_.training_upper);
  const double x[2] = {0.3, -0.8};
  EXPECT_EQ(loaded.model.Value(x), saved_.model.Value(x));

  std::string text = Read("q.json");
  const size_t at = text.find("\"quadratic\"");
  ASSERT_NE(at, std::string::npos);
  Write("no_quadratic.json", text.substr(0, at) + "\"quadratic_was_here\"" +
                                 text.substr(at + std::string("\"quadratic\"").size()));
  EXPECT_FALSE(LoadModel(Path("no_quadratic.json"), &loaded, &error));
  EXPECT_NE(error.find("quadratic"), std::string::npos) << error;

  saved_.model = testing::RandomModel(DoubleIntegrator(), 5, 1);
  saved_.training_lower = saved_.training_upper = Eigen::VectorXd();
  ASSERT_TRUE(SaveModel(Path("old.json"), saved_, &error)) << error;
  text = Read("old.json");
  const size_t box = text.find("\"training_box\"");
  ASSERT_NE(box, std::string::npos);
  Write("old2.json", text.substr(0, box) + "\"training_box_gone\"" +
                         text.substr(box + std::string("\"training_box\"").size()));
  ASSERT_TRUE(LoadModel(Path("old2.json"), &loaded, &error)) << error;
  EXPECT_EQ(loaded.training_lower, saved_.domain_lower);
}

// A saved model's quadratic part is checked against the problem, not by the loader: under the
// Hessian constraint it must be the problem's LQR P after the JSON round trip (exactly, here, so
// far inside kQuadraticTolerance), and anything else is refused with the largest difference.
TEST_F(ModelIoTest, QuadraticMustBeTheProblemsP) {
  const DoubleIntegrator problem;
  ValueModelOptions options;  // the default Hessian constraint
  options.num_hidden = 10;
  saved_.model = ValueModel(options, Eigen::Vector2d(1, 1));
  const Eigen::MatrixXd p = SolveLqr(problem).p;
  saved_.model.set_quadratic(p);
  std::string error;
  ASSERT_TRUE(SaveModel(Path("p.json"), saved_, &error)) << error;
  SavedModel loaded;
  ASSERT_TRUE(LoadModel(Path("p.json"), &loaded, &error)) << error;
  EXPECT_TRUE(CheckQuadratic(problem, loaded.model, &error)) << error;
  // Another LQR P: the nonlinear problem's, of the same size.
  EXPECT_FALSE(CheckQuadratic(Nonlinear(), loaded.model, &error));
  EXPECT_NE(error.find("quadratic: not the LQR solution P"), std::string::npos) << error;

  ValueModel edited = loaded.model;
  edited.set_quadratic(-p);  // negative definite
  EXPECT_FALSE(CheckQuadratic(problem, edited, &error));
  EXPECT_NE(error.find("differs by up to"), std::string::npos) << error;
  // 1e-6 relative: a hundred times the tolerance.
  Eigen::MatrixXd perturbed = p;
  perturbed(0, 0) *= 1 + 1e-6;
  edited.set_quadratic(perturbed);
  EXPECT_FALSE(CheckQuadratic(problem, edited, &error));
  // Rounding-sized differences (1e-12 of |P|) are another Riccati solve's, accepted.
  perturbed = p;
  perturbed(0, 1) += 1e-12 * p.norm();
  edited.set_quadratic(perturbed);
  EXPECT_TRUE(CheckQuadratic(problem, edited, &error)) << error;

  // Without the Hessian constraint the solver leaves it zero.
  ValueModel free = testing::RandomModel(problem, 5, 1);
  EXPECT_TRUE(CheckQuadratic(problem, free, &error)) << error;
  free.set_quadratic(p);
  EXPECT_FALSE(CheckQuadratic(problem, free, &error));
  EXPECT_NE(error.find("must be zero with origin_constraint value_and_gradient"),
            std::string::npos)
      << error;
}
}  // namespace
}  // namespace xtfc
