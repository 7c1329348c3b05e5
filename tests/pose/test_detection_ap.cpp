// Detection AP against hand-computed cases: each expected value below is worked out from the VOC all-point
// definition in the comment beside it, not from the implementation.
#include <gtest/gtest.h>

#include <cmath>

#include "pose/detection_ap.h"

using namespace dpod::pose;

namespace {
const cv::Rect kA(0, 0, 10, 10), kB(20, 0, 10, 10), kC(0, 40, 20, 20);
}

TEST(DetectionAp, BoxIou) {
  EXPECT_DOUBLE_EQ(box_iou(kA, kA), 1.0);
  EXPECT_DOUBLE_EQ(box_iou(kA, kB), 0.0);
  EXPECT_DOUBLE_EQ(box_iou(kA, cv::Rect(5, 0, 10, 10)), 50.0 / 150.0);
  EXPECT_DOUBLE_EQ(box_iou(kA, cv::Rect(0, 0, 0, 10)), 0.0);
}

TEST(DetectionAp, AveragePrecisionOfARankedList) {
  // T F T of 3 positives: (recall, precision) (1/3, 1), (1/3, 1/2), (2/3, 2/3); interpolated 1 up to 1/3,
  // 2/3 up to 2/3, 0 beyond: 1/3 + 2/9.
  EXPECT_NEAR(average_precision({true, false, true}, 3), 1.0 / 3 + 2.0 / 9, 1e-12);
  // F F T T of 2: raw precision 1/3 at recall 1/2 and 1/2 at 1; interpolated 1/2 for both steps -> 0.5
  // (without the interpolation 5/12).
  EXPECT_DOUBLE_EQ(average_precision({false, false, true, true}, 2), 0.5);
  EXPECT_DOUBLE_EQ(average_precision({true, true}, 2), 1.0);
  EXPECT_DOUBLE_EQ(average_precision({}, 2), 0.0);
  EXPECT_DOUBLE_EQ(average_precision({true}, 0), 0.0);
}

TEST(DetectionAp, PerfectDetectorIsOne) {
  const std::vector<GtBox> gts = {{0, 1, kA}, {0, 1, kB}, {1, 1, kA}, {1, 2, kC}};
  const std::vector<ScoredBox> dets = {{0, 1, kA, 0.9}, {0, 1, kB, 0.3}, {1, 1, kA, 0.5}, {1, 2, kC, 0.7}};
  const DetectionApReport r = detection_ap(gts, dets);
  ASSERT_EQ(r.objects.size(), 2u);
  EXPECT_DOUBLE_EQ(r.objects[0].ap, 1.0);
  EXPECT_EQ(r.objects[0].gts, 3);
  EXPECT_EQ(r.objects[0].true_positives, 3);
  EXPECT_DOUBLE_EQ(r.objects[1].ap, 1.0);
  EXPECT_DOUBLE_EQ(r.mean_ap, 1.0);
}

TEST(DetectionAp, FalsePositiveRankedFirstHalvesAp) {
  // F T of 1 positive: precision 1/2 at recall 1 -> 0.5. The false positive is a box on nothing and, with
  // a lower score, would not count at all (AP 1), so the order matters.
  const std::vector<GtBox> gts = {{0, 1, kA}};
  EXPECT_DOUBLE_EQ(detection_ap(gts, {{0, 1, kB, 0.9}, {0, 1, kA, 0.8}}).mean_ap, 0.5);
  EXPECT_DOUBLE_EQ(detection_ap(gts, {{0, 1, kB, 0.7}, {0, 1, kA, 0.8}}).mean_ap, 1.0);
  // The same box in another image, or of another object, does not match.
  const DetectionApReport other = detection_ap(gts, {{1, 1, kA, 0.9}, {0, 3, kA, 0.9}});
  EXPECT_DOUBLE_EQ(other.objects[0].ap, 0.0);
  EXPECT_EQ(other.objects[0].false_positives, 1);
  EXPECT_TRUE(std::isnan(other.objects[1].ap));  // object 3 has no GT box
  EXPECT_DOUBLE_EQ(other.mean_ap, 0.0);          // ... and is not in the mean
}

TEST(DetectionAp, DuplicatesAreFalsePositives) {
  // One instance found twice, then the other: T F T of 2 positives -> (0.5, 1), (0.5, 0.5), (1, 2/3):
  // 0.5 * 1 + 0.5 * 2/3.
  const std::vector<GtBox> gts = {{0, 1, kA}, {0, 1, kB}};
  const DetectionApReport r =
      detection_ap(gts, {{0, 1, kA, 0.9}, {0, 1, cv::Rect(1, 0, 10, 10), 0.8}, {0, 1, kB, 0.7}});
  EXPECT_NEAR(r.mean_ap, 0.5 + 1.0 / 3, 1e-12);
  EXPECT_EQ(r.objects[0].false_positives, 1);
  EXPECT_EQ(r.objects[0].true_positives, 2);
}

TEST(DetectionAp, GreedyByScoreNotByIou) {
  // The better-scored detection takes kA although the other overlaps it exactly; the second then has no
  // free GT box: T F of 2 positives -> 0.5. Input order does not matter, the scores do.
  const std::vector<GtBox> gts = {{0, 1, kA}, {0, 1, kB}};
  const DetectionApReport r = detection_ap(gts, {{0, 1, kA, 0.5}, {0, 1, cv::Rect(1, 0, 10, 10), 0.9}});
  EXPECT_DOUBLE_EQ(r.mean_ap, 0.5);
  EXPECT_EQ(r.objects[0].true_positives, 1);
}

TEST(DetectionAp, BelowTheIouThresholdIsAFalsePositive) {
  const std::vector<GtBox> gts = {{0, 1, kA}};
  const std::vector<ScoredBox> dets = {{0, 1, cv::Rect(5, 0, 10, 10), 0.9}};  // IoU 1/3
  EXPECT_DOUBLE_EQ(detection_ap(gts, dets).mean_ap, 0.0);
  EXPECT_DOUBLE_EQ(detection_ap(gts, dets, 0.3).mean_ap, 1.0);
}

TEST(DetectionAp, NoDetectionsIsZero) {
  const DetectionApReport r = detection_ap({{0, 1, kA}, {0, 2, kB}}, {});
  ASSERT_EQ(r.objects.size(), 2u);
  EXPECT_DOUBLE_EQ(r.objects[0].ap, 0.0);
  EXPECT_DOUBLE_EQ(r.mean_ap, 0.0);
  EXPECT_TRUE(std::isnan(detection_ap({}, {}).mean_ap));
}

TEST(DetectionAp, IgnoredGtBoxesCountNeitherWay) {
  // A detection of an ignored instance (kB) is dropped from the ranking: the list is just T of 1 positive.
  // Had it been a false positive, ranked first, AP would be 0.5.
  const std::vector<ScoredBox> dets = {{0, 1, kB, 0.9}, {0, 1, kA, 0.8}};
  const DetectionApReport r = detection_ap({{0, 1, kA}, {0, 1, kB, true}}, dets);
  EXPECT_DOUBLE_EQ(r.mean_ap, 1.0);
  EXPECT_EQ(r.objects[0].gts, 1);
  EXPECT_EQ(r.objects[0].ignored, 1);
  EXPECT_EQ(r.objects[0].false_positives, 0);
  // An ignored box that nothing detects changes nothing.
  EXPECT_DOUBLE_EQ(detection_ap({{0, 1, kA}, {0, 1, kC, true}}, {{0, 1, kA, 0.5}}).mean_ap, 1.0);
  EXPECT_EQ(detection_ap_json(r)["objects"][0]["ignored"], 1);
}
