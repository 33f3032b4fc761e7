// Quality on the repository's real photos (ECU sample, Pratheepan face and family): 5-fold
// cross-validation by photo, so every photo is scored by a model that never saw it. The default
// must beat the seed's 25^3 histogram and the rule-based classifier by a clear margin.
// Measured (docs/skin.md): default 0.680, seed histogram + LR 0.616, rule-based 0.591.
#include <gtest/gtest.h>

#include "headloc/skin/skin_training.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;

constexpr double kMinF1 = 0.65;           // the default's pooled per-pixel F1
constexpr double kMarginOverRule = 0.05;  // F1 points above the rule-based classifier
constexpr double kMarginOverSeed = 0.03;  // F1 points above the seed's histogram + LR

TEST(SkinQuality, DefaultBeatsSeedAndRuleOnPhotosItNeverSaw) {
  const fs::path d = fs::path(HEADLOC_SOURCE_DIR) / "data" / "skin";
  SkinTrainingInput in;
  in.pairs = pair_skin_photos({d / "ecu-sample" / "images", d / "pratheepan" / "FacePhoto",
                               d / "pratheepan" / "FamilyPhoto"},
                              {d / "ecu-sample" / "masks", d / "pratheepan" / "GroundT_FacePhoto",
                               d / "pratheepan" / "GroundT_FamilyPhoto"})
                 .pairs;
  ASSERT_EQ(in.pairs.size(), 60u);
  const SkinCrossValidation cv = cross_validate_skin_model(in, default_skin_training_options(), 5);
  ASSERT_EQ(cv.scores.size(), 5u);
  const SkinRates& def = cv.scores[0].pixels;
  const SkinRates& seed = cv.scores[1].pixels;
  const SkinRates& rule = cv.scores[3].pixels;
  EXPECT_EQ(cv.scores[1].name, "seed histogram + likelihood ratio");
  EXPECT_EQ(cv.scores[3].name, "rule-based");
  // Every photo scored once: the pooled counts are all the pixels.
  EXPECT_EQ(def.tp + def.fp + def.tn + def.fn, rule.tp + rule.fp + rule.tn + rule.fn);
  EXPECT_GT(def.f1(), kMinF1);
  EXPECT_GT(def.f1(), rule.f1() + kMarginOverRule);
  EXPECT_GT(def.f1(), seed.f1() + kMarginOverSeed);
  std::cout << "5-fold F1: default " << def.f1() << ", seed histogram + LR " << seed.f1()
            << ", rule-based " << rule.f1() << "\n";
}

}  // namespace
}  // namespace headloc
