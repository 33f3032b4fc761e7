// headloc-train-pose end to end on a few persons of the bundled heads (data/heads): --networks 2
// writes the model that --combine makes of a run and a run with the next seed (the same bytes but
// the description), its file reads back as two networks, --huber trains another network than
// the squared error, and bad options and files are refused naming them.
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <gtest/gtest.h>

#include "../common/command.h"
#include "headloc/pose/pose_estimator.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
const std::string kBin = std::string(HEADLOC_BINARY_DIR) + "/bin/";
const std::string kSrc = HEADLOC_SOURCE_DIR;

struct Dir {
  fs::path path;
  Dir() {
    path = fs::temp_directory_path() / ("headloc_train_pose_" + std::to_string(::getpid()));
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~Dir() { fs::remove_all(path); }
  std::string operator/(const std::string& f) const { return (path / f).string(); }
};
const Dir& dir() {
  static const Dir d;
  return d;
}

// A tiny training: 8 persons of identities 0 and 1, 4 views each, 2 epochs (a few seconds).
test::CommandResult train(const std::string& out, const std::string& args) {
  return test::run_shell("cd " + kSrc + " && " + kBin +
                         "headloc-train-pose --heads data/heads --train-identities 0,1 "
                         "--eval-identities 2 --train-people 8 --views 4 --epochs 2 "
                         "--eval-people 0 --threads 1 --out " +
                         dir() / out + " " + args);
}

// The model file without its description line (which says how it was made).
std::string without_description(const std::string& path) {
  std::istringstream in(test::read_text(path));
  std::string out;
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("description:", 0) != 0) out += line + "\n";
  }
  return out;
}

TEST(TrainPoseCli, TwoNetworksAreARunAndTheNextSeedsRunCombined) {
  const auto both = train("n2.yml", "");  // two networks: the default
  ASSERT_EQ(both.status, 0) << both.output;
  EXPECT_NE(both.output.find("network 2 of 2 (seed 2)"), std::string::npos) << both.output;
  EXPECT_NE(both.output.find("the mean of 2 networks"), std::string::npos) << both.output;
  const auto one = train("s1.yml", "--networks 1");
  ASSERT_EQ(one.status, 0) << one.output;
  const auto two = train("s2.yml", "--networks 1 --seed 2");
  ASSERT_EQ(two.status, 0) << two.output;
  const auto joined = test::run_shell(kBin + "headloc-train-pose --combine " + dir() / "s1.yml" +
                                      "," + dir() / "s2.yml" + " --out " + dir() / "c.yml");
  ASSERT_EQ(joined.status, 0) << joined.output;
  EXPECT_NE(joined.output.find("2 networks"), std::string::npos) << joined.output;
  const std::string n2 = without_description(dir() / "n2.yml");
  ASSERT_FALSE(n2.empty());
  EXPECT_EQ(n2, without_description(dir() / "c.yml"));
  EXPECT_NE(n2, without_description(dir() / "s1.yml"));

  const PoseModel m = PoseModel::read(dir() / "n2.yml");
  EXPECT_EQ(m.networks(), 2);
  EXPECT_NE(m.description.find("--networks 2"), std::string::npos) << m.description;
  const PoseModel c = PoseModel::read(dir() / "c.yml");
  EXPECT_NE(c.description.find("with the networks of"), std::string::npos) << c.description;
}

TEST(TrainPoseCli, HuberLossTrainsAnotherNetwork) {
  const auto squared = train("sq.yml", "--networks 1");
  ASSERT_EQ(squared.status, 0) << squared.output;
  const auto huber = train("hu.yml", "--networks 1 --huber 5,0");
  ASSERT_EQ(huber.status, 0) << huber.output;
  const PoseModel h = PoseModel::read(dir() / "hu.yml");
  EXPECT_NE(h.description.find("--huber 5,0"), std::string::npos) << h.description;
  EXPECT_NE(without_description(dir() / "sq.yml"), without_description(dir() / "hu.yml"));
}

TEST(TrainPoseCli, BadOptionsAndFilesAreRefusedNamingThem) {
  const auto check = [](const test::CommandResult& r, const std::string& says) {
    EXPECT_EQ(r.status, 1) << r.output;
    EXPECT_NE(r.output.find(says), std::string::npos) << r.output;
  };
  check(train("x.yml", "--networks 0"), "--networks");
  check(train("x.yml", "--networks 2 --regressor krr"), "--networks");
  // The other regressors train one model by default.
  const auto krr = train("krr.yml", "--regressor krr --centres 50 --pca 8");
  EXPECT_EQ(krr.status, 0) << krr.output;
  check(train("x.yml", "--huber -1"), "--huber");
  check(train("x.yml", "--huber 5,x"), "--huber");
  const std::string prog = kBin + "headloc-train-pose --out " + dir() / "x.yml";
  check(test::run_shell(prog + " --combine " + dir() / "only.yml"), "two or more model files");
  check(test::run_shell(prog + " --combine " + dir() / "missing.yml," + dir() / "other.yml"),
        "missing.yml");
  fs::create_directories(dir().path);
  { std::ofstream(dir() / "garbage.yml") << "%YAML:1.0\n---\nformat: nothing\n"; }
  check(test::run_shell(prog + " --combine " + dir() / "garbage.yml," + dir() / "garbage.yml"),
        "garbage.yml");
}

}  // namespace
}  // namespace headloc
