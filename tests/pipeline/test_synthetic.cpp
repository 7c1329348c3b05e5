// Synthetic training data: determinism, targets against a plain render of the sampled scene, background
// pasting, jitter range, viewpoints on the upper hemisphere, background folders (BGR -> RGB), LM-O, and the
// canonical poses of symmetric objects.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cstring>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <random>

#include "renderer/bop_scene.h"
#include "pipeline/synthetic.h"
#include "runtime/device.h"
#include "support/test_meshes.h"

namespace dpod::render {
namespace {
namespace fs = std::filesystem;

using test::device;

// A box of the given half sizes, 24 vertices so that each face has its own normal.
Mesh box(float hx, float hy, float hz) {
  Mesh m;
  for (int axis = 0; axis < 3; ++axis)
    for (int sign = -1; sign <= 1; sign += 2) {
      const uint32_t base = uint32_t(m.positions.size());
      for (int k = 0; k < 4; ++k) {
        Eigen::Vector3f p;
        p[axis] = float(sign);
        p[(axis + 1) % 3] = (k & 1) ? 1.f : -1.f;
        p[(axis + 2) % 3] = (k & 2) ? 1.f : -1.f;
        m.positions.push_back(p.cwiseProduct(Eigen::Vector3f(hx, hy, hz)));
        m.colors.emplace_back(0.3f + 0.2f * axis, 0.7f, sign > 0 ? 0.9f : 0.2f);
      }
      if (sign > 0)
        m.indices.insert(m.indices.end(), {base, base + 1, base + 3, base, base + 3, base + 2});
      else
        m.indices.insert(m.indices.end(), {base, base + 3, base + 1, base, base + 2, base + 3});
    }
  return test::finish(m, "box");
}

struct Fixture {
  Renderer renderer{device()};
  std::vector<SynthObject> objects;
  Fixture() {
    objects.push_back(make_synth_object(
        renderer, make_correspondence_model(test::sphere(40.f, 3), Projection::Spherical), 0));
    objects.push_back(
        make_synth_object(renderer, make_correspondence_model(box(50, 30, 20), Projection::Spherical), 0));
    objects.push_back(make_synth_object(
        renderer, make_correspondence_model(test::sphere(25.f, 2), Projection::Spherical), 7));
  }
};

// A plain render of a sampled image's objects (instance_id = index + 1) with its lights.
Frame render_scene(Fixture& fx, const Camera& camera, const SynthImageInfo& info) {
  std::vector<Object> objs;
  for (size_t i = 0; i < info.instances.size(); ++i) {
    const auto& s = info.instances[i];
    objs.push_back({fx.objects[s.object].mesh, s.R, s.t, s.class_id, uint16_t(i + 1)});
  }
  RenderOptions opt;
  opt.shading = info.shading;
  return fx.renderer.render(camera, objs, opt);
}

SynthConfig small_config() {
  SynthConfig c;
  c.width = 160, c.height = 120;
  c.min_distance = 300, c.max_distance = 700;
  return c;
}

SynthConfig no_jitter(SynthConfig c) {
  c.brightness = c.contrast = c.saturation = c.noise = 0;
  return c;
}

std::vector<std::vector<float>> download(const SynthBatch& b) {
  return {b.image.download(), b.mask.download(), b.u.download(), b.v.download(), b.background.download()};
}

// Pixels of batch image b that disagree with a plain render `f` of its scene: the mask (instances 1..objects
// are the objects: their class; other pixels 0), u and v (the render's on objects, else 0), the image (the
// render's wherever anything is drawn, distractors too, else the background). t: download() of the batch.
struct Mismatches {
  int mask = 0, uv = 0, rgb = 0, bg = 0;
};
Mismatches compare_to_render(const Frame& f, const std::vector<std::vector<float>>& t, int b,
                             size_t objects) {
  const int W = f.instance_id.cols, H = f.instance_id.rows, P = W * H;
  const auto &img = t[0], &mask = t[1], &u = t[2], &v = t[3], &bg = t[4];
  Mismatches n;
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const int i = y * W + x, m = b * P + i, inst = f.instance_id.at<uint16_t>(y, x);
      const bool object = inst > 0 && size_t(inst) <= objects;
      n.mask += mask[m] != (object ? float(f.object_id.at<uint16_t>(y, x)) : 0.f);
      const cv::Vec2b c = f.uv.at<cv::Vec2b>(y, x);
      n.uv += object ? (u[m] != float(c[0]) || v[m] != float(c[1])) : (u[m] != 0.f || v[m] != 0.f);
      for (int k = 0; k < 3; ++k) {
        const float got = img[(b * 3 + k) * P + i];
        if (inst > 0)
          n.rgb += std::abs(got - f.rgb.at<cv::Vec3b>(y, x)[k] / 255.f) > 1e-5f;
        else
          n.bg += std::abs(got - bg[(b * 3 + k) * P + i]) > 1e-5f;
      }
    }
  return n;
}

TEST(Synthetic, SameSeedIsBitIdenticalOtherSeedDiffers) {
  Fixture fx;
  auto run = [&](uint64_t seed) {
    SyntheticGenerator g(device(), fx.renderer, fx.objects, small_config(), seed);
    auto first = download(g.next_batch(2));
    auto second = download(g.next_batch(3));
    first.insert(first.end(), second.begin(), second.end());
    return first;
  };
  const auto a = run(42), b = run(42), c = run(43);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a[i].size(), b[i].size());
    EXPECT_EQ(0, std::memcmp(a[i].data(), b[i].data(), a[i].size() * 4)) << "tensor " << i;
  }
  EXPECT_NE(0, std::memcmp(a[0].data(), c[0].data(), a[0].size() * 4));  // images
  EXPECT_NE(0, std::memcmp(a[4].data(), c[4].data(), a[4].size() * 4));  // backgrounds
  EXPECT_NE(0, std::memcmp(a[0].data(), a[5].data(), a[0].size() * 4));  // two batches of one stream
}

// With jitter and noise off, the image is exactly the render where an object is and the background
// elsewhere, and the targets are the renderer's ids and uv of the same scene.
TEST(Synthetic, TargetsAndPastingMatchAPlainRender) {
  Fixture fx;
  SynthConfig cfg = no_jitter(small_config());
  cfg.min_objects = 2, cfg.max_objects = 3;
  SyntheticGenerator g(device(), fx.renderer, fx.objects, cfg, 5);
  const int B = 3, W = cfg.width, H = cfg.height, P = W * H;
  SynthBatch batch = g.next_batch(B);
  ASSERT_EQ(batch.image.shape(), (vk::Shape{B, 3, H, W}));
  ASSERT_EQ(batch.mask.shape(), (vk::Shape{B, 1, H, W}));
  const auto t = download(batch);
  for (int b = 0; b < B; ++b) {
    const SynthImageInfo& info = batch.info[b];
    ASSERT_GE(info.instances.size(), 2u);
    Frame f = render_scene(fx, batch.camera, info);
    int fg = 0;
    for (int k = 0; k < P; ++k) fg += f.instance_id.at<uint16_t>(k / W, k % W) != 0;
    const Mismatches n = compare_to_render(f, t, b, info.instances.size());
    EXPECT_GT(fg, 200) << "image " << b;
    EXPECT_EQ(n.mask, 0) << "image " << b;
    EXPECT_EQ(n.uv, 0) << "image " << b;
    EXPECT_EQ(n.rgb, 0) << "image " << b;
    EXPECT_EQ(n.bg, 0) << "image " << b;
  }
}

// Distractors (SynthConfig::max_distractors) are in the image as rendered, background in the targets, and
// occlude the objects as any object does; the objects' own poses and the stream without them are unchanged.
TEST(Synthetic, DistractorsAreRenderedAsBackground) {
  Fixture fx;
  const std::vector<SynthObject> distractors = make_distractors(fx.renderer, 6, 11);
  ASSERT_EQ(distractors.size(), 6u);
  SynthConfig cfg = no_jitter(small_config());
  cfg.min_objects = 2, cfg.max_objects = 3;
  EXPECT_THROW(
      {
        SynthConfig with = cfg;
        with.max_distractors = 4;
        SyntheticGenerator g(device(), fx.renderer, fx.objects, with, 5);  // no meshes for them
      },
      std::invalid_argument);
  // max_distractors 0: the meshes change nothing, bit for bit.
  {
    SyntheticGenerator plain(device(), fx.renderer, fx.objects, cfg, 5);
    SyntheticGenerator given(device(), fx.renderer, fx.objects, cfg, 5, distractors);
    const auto a = download(plain.next_batch(2)), b = download(given.next_batch(2));
    for (size_t i = 0; i < a.size(); ++i)
      EXPECT_EQ(0, std::memcmp(a[i].data(), b[i].data(), a[i].size() * 4));
  }
  SyntheticGenerator before(device(), fx.renderer, fx.objects, cfg, 5);
  cfg.max_distractors = 8;
  SyntheticGenerator g(device(), fx.renderer, fx.objects, cfg, 5, distractors);
  const int B = 4, W = cfg.width, H = cfg.height;
  const SynthBatch old_batch = before.next_batch(1);
  SynthBatch batch = g.next_batch(B);
  // Image 0's objects are where they were without distractors (those are drawn after everything else).
  ASSERT_EQ(batch.info[0].instances.size(), old_batch.info[0].instances.size());
  for (size_t i = 0; i < batch.info[0].instances.size(); ++i)
    EXPECT_LT((batch.info[0].instances[i].t - old_batch.info[0].instances[i].t).norm(), 1e-12);
  const auto t = download(batch);
  int distractor_px = 0, hidden = 0, drawn = 0;
  for (int b = 0; b < B; ++b) {
    const SynthImageInfo& info = batch.info[b];
    drawn += int(info.distractors.size());
    std::vector<Object> objs, alone;
    for (size_t i = 0; i < info.instances.size(); ++i) {
      const auto& s = info.instances[i];
      objs.push_back({fx.objects[s.object].mesh, s.R, s.t, s.class_id, uint16_t(i + 1)});
    }
    alone = objs;
    for (size_t i = 0; i < info.distractors.size(); ++i) {
      const auto& d = info.distractors[i];
      objs.push_back({distractors[d.object].mesh, d.R, d.t, 0, uint16_t(info.instances.size() + i + 1)});
    }
    RenderOptions opt;
    opt.shading = info.shading;
    const Frame f = fx.renderer.render(batch.camera, objs, opt),
                o = fx.renderer.render(batch.camera, alone, opt);
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        const bool distractor = size_t(f.instance_id.at<uint16_t>(y, x)) > info.instances.size();
        distractor_px += distractor;
        hidden += distractor && o.instance_id.at<uint16_t>(y, x) != 0;  // an object pixel it covers
      }
    const Mismatches n = compare_to_render(f, t, b, info.instances.size());
    EXPECT_EQ(n.mask, 0) << "image " << b;
    EXPECT_EQ(n.uv, 0) << "image " << b;
    EXPECT_EQ(n.rgb, 0) << "image " << b;
    EXPECT_EQ(n.bg, 0) << "image " << b;
  }
  EXPECT_GT(drawn, 4);             // 0..8 per image
  EXPECT_GT(distractor_px, 1000);  // they show
  EXPECT_GT(hidden, 0);            // and hide parts of objects
}

TEST(Synthetic, StrongJitterStaysInUnitRangeAndLeavesTargets) {
  Fixture fx;
  SynthConfig strong = small_config();
  strong.brightness = 0.9f, strong.contrast = 0.9f, strong.saturation = 1.0f, strong.noise = 0.4f;
  SyntheticGenerator a(device(), fx.renderer, fx.objects, strong, 9);
  SyntheticGenerator b(device(), fx.renderer, fx.objects, no_jitter(small_config()), 9);
  SynthBatch ja = a.next_batch(4), jb = b.next_batch(4);
  const auto img = ja.image.download();
  int zeros = 0, ones = 0;
  for (float x : img) {
    ASSERT_TRUE(x >= 0.f && x <= 1.f) << x;
    zeros += x == 0.f, ones += x == 1.f;
  }
  EXPECT_GT(zeros + ones, 0);  // the clamp did act: the ranges above are meant to saturate
  // Jitter draws come after the scene draws of each image, so both streams sample the same scenes.
  EXPECT_EQ(ja.mask.download(), jb.mask.download());
  EXPECT_EQ(ja.u.download(), jb.u.download());
  EXPECT_NE(img, jb.image.download());
}

TEST(Synthetic, ProceduralBackgroundsAreClutteredAndDistinct) {
  Fixture fx;
  SyntheticGenerator g(device(), fx.renderer, fx.objects, small_config(), 3);
  const SynthConfig& c = g.config();
  const auto bg = g.next_batch(2).background.download();
  const size_t n = size_t(3) * c.width * c.height;
  for (int b = 0; b < 2; ++b) {
    double sum = 0, sq = 0;
    for (size_t i = 0; i < n; ++i) {
      const float x = bg[b * n + i];
      ASSERT_TRUE(x >= 0.f && x <= 1.f);
      sum += x, sq += double(x) * x;
    }
    const double mean = sum / n, sd = std::sqrt(sq / n - mean * mean);
    EXPECT_GT(sd, 0.05) << "background " << b << " is nearly flat";
  }
  EXPECT_NE(0, std::memcmp(bg.data(), bg.data() + n, n * 4));
}

TEST(Synthetic, ViewpointsOnTheUpperHemisphere) {
  const Eigen::Matrix3d K = Camera().K();
  // Straight above: the camera sits at centre + d * z and looks down the model's -z.
  const Eigen::Vector3d centre(5, -3, 10);
  Pose p = SyntheticGenerator::viewpoint_pose(centre, Eigen::Vector3d::UnitZ(), 600, 0.3,
                                              Eigen::Vector2d(K(0, 2), K(1, 2)), K);
  EXPECT_LT((-p.R.transpose() * p.t - (centre + Eigen::Vector3d(0, 0, 600))).norm(), 1e-9);
  EXPECT_LT((p.R.transpose() * Eigen::Vector3d::UnitZ() - Eigen::Vector3d(0, 0, -1)).norm(), 1e-9);

  Fixture fx;
  SynthConfig cfg = small_config();
  SyntheticGenerator g(device(), fx.renderer, fx.objects, cfg, 11);
  SynthBatch batch = g.next_batch(24);
  const Eigen::Matrix3d Kg = batch.camera.K();
  int count = 0;
  double max_axis_z = -1;
  for (const auto& info : batch.info)
    for (const auto& s : info.instances) {
      const SynthObject& o = fx.objects[s.object];
      const Eigen::Vector3d c = o.centre.cast<double>(), eye = -s.R.transpose() * s.t;
      // The camera is above the object's centre, at a distance in range; the viewing ray to the centre
      // points down in the object frame, and the centre's image (bounding sphere too) lies in the image.
      EXPECT_GE(eye.z() - c.z(), -1e-9);
      const double d = (eye - c).norm();
      EXPECT_GE(d, cfg.min_distance - 1e-6);
      EXPECT_LE(d, cfg.max_distance + 1e-6);
      EXPECT_LE((c - eye).normalized().z(), 1e-9);
      const Eigen::Vector3d q = Kg * (s.R * c + s.t);
      const double r_px = std::max(Kg(0, 0), Kg(1, 1)) * o.radius / d;
      EXPECT_GE(q.x() / q.z(), std::min(r_px, cfg.width / 2.0) - 1e-6);
      EXPECT_LE(q.x() / q.z(), cfg.width - std::min(r_px, cfg.width / 2.0) + 1e-6);
      EXPECT_GE(q.y() / q.z(), std::min(r_px, cfg.height / 2.0) - 1e-6);
      EXPECT_LE(q.y() / q.z(), cfg.height - std::min(r_px, cfg.height / 2.0) + 1e-6);
      // The optical axis itself points down too, up to the half field of view of the turn to the pixel.
      max_axis_z = std::max(max_axis_z, (s.R.transpose() * Eigen::Vector3d::UnitZ()).z());
      ++count;
    }
  EXPECT_GT(count, 24);
  EXPECT_LT(max_axis_z, 0.5);
}

TEST(Synthetic, BackgroundFolderIsReadAsRgb) {
  const fs::path dir = fs::temp_directory_path() / ("dpod_synth_bg_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  // Solid BGR images: pure blue and pure red on disk must arrive as RGB (0, 0, 1) and (1, 0, 0).
  cv::imwrite((dir / "a.png").string(), cv::Mat(90, 200, CV_8UC3, cv::Scalar(255, 0, 0)));
  cv::imwrite((dir / "b.jpg").string(), cv::Mat(300, 100, CV_8UC3, cv::Scalar(0, 0, 255)));
  Fixture fx;
  SynthConfig cfg = small_config();
  cfg.backgrounds = dir.string();
  SyntheticGenerator g(device(), fx.renderer, fx.objects, cfg, 1);
  EXPECT_EQ(g.background_files().size(), 2u);
  SynthBatch batch = g.next_batch(6);
  const auto bg = batch.background.download();
  const size_t P = size_t(cfg.width) * cfg.height;
  for (int b = 0; b < 6; ++b) {
    const int which = batch.info[b].background;
    ASSERT_TRUE(which == 0 || which == 1);
    const Eigen::Vector3f want = which == 0 ? Eigen::Vector3f(0, 0, 1) : Eigen::Vector3f(1, 0, 0);
    for (int k = 0; k < 3; ++k)
      EXPECT_NEAR(bg[(b * 3 + k) * P + P / 2 + 7], want[k], 0.02) << "image " << b << " channel " << k;
  }
  fs::remove_all(dir);
}

TEST(Synthetic, LmoModels) {
  const char* shared = test::shared_dir();
  if (!shared || !fs::exists(fs::path(shared) / "datasets/lmo/models"))
    GTEST_SKIP() << "needs DPOD_SHARED with datasets/lmo";
  Renderer renderer(device());
  ModelCache models(renderer, (fs::path(shared) / "datasets/lmo/models").string(), Projection::Spherical);
  const int ids[] = {1, 5, 6, 8, 9, 10, 11, 12};
  std::vector<SynthObject> objects;
  for (int i = 0; i < 8; ++i) {
    const CorrespondenceModel& cm = *models.correspondence(ids[i]);
    SynthObject o;
    o.mesh = models.gpu(ids[i]);
    o.class_id = uint16_t(i + 1);
    o.centre = 0.5f * (cm.mesh.bbox_min + cm.mesh.bbox_max);
    o.radius = 0.5f * (cm.mesh.bbox_max - cm.mesh.bbox_min).norm();
    objects.push_back(o);
  }
  SyntheticGenerator g(device(), renderer, objects, SynthConfig{}, 2);
  SynthBatch batch = g.next_batch(2);
  const auto mask = batch.mask.download();
  std::vector<int> seen(9, 0);
  for (float m : mask) {
    ASSERT_TRUE(m >= 0 && m <= 8 && m == std::floor(m)) << m;
    seen[int(m)]++;
  }
  size_t expected = 0;
  for (const auto& info : batch.info) expected += info.instances.size();
  int present = 0;
  for (int k = 1; k <= 8; ++k) present += seen[k] > 50;
  EXPECT_GE(present, 2);
  EXPECT_LE(size_t(present), expected);
}

TEST(Synthetic, MinimumSeparationKeepsObjectsApart) {
  // Objects small enough that three fit with room to spare: every pair of centres must then be at
  // least min_separation x (sum of projected radii) apart; without the option, some pair is closer.
  Fixture fx;
  auto closest = [&](float separation) {
    SynthConfig cfg = small_config();
    cfg.min_objects = cfg.max_objects = 3;
    cfg.min_distance = 500, cfg.max_distance = 600;
    cfg.min_separation = separation;
    SyntheticGenerator g(device(), fx.renderer, fx.objects, cfg, 5);
    SynthBatch batch = g.next_batch(48);
    const Eigen::Matrix3d K = batch.camera.K();
    double worst = 1e9;  // min over pairs of distance / (r_i + r_j)
    for (const auto& info : batch.info)
      for (size_t i = 0; i < info.instances.size(); ++i)
        for (size_t j = i + 1; j < info.instances.size(); ++j) {
          auto centre_px = [&](const SynthInstance& s, double& r) {
            const SynthObject& o = fx.objects[s.object];
            const Eigen::Vector3d c = s.R * o.centre.cast<double>() + s.t;
            r = std::max(K(0, 0), K(1, 1)) * o.radius / c.norm();
            const Eigen::Vector3d q = K * c;
            return Eigen::Vector2d(q.x() / q.z(), q.y() / q.z());
          };
          double ri = 0, rj = 0;
          const Eigen::Vector2d a = centre_px(info.instances[i], ri), b = centre_px(info.instances[j], rj);
          worst = std::min(worst, (a - b).norm() / (ri + rj));
        }
    return worst;
  };
  EXPECT_GE(closest(0.8f), 0.8 - 1e-3);
  EXPECT_LT(closest(0.0f), 0.8);
}

}  // namespace
}  // namespace dpod::render

namespace dpod::render {
namespace {

// Object crops (SynthConfig::max_fill, the zoom stage's training images): crop_K, every object's bounding
// sphere a fill fraction of the shorter side, the first object at the centre (+-10%), the targets those of
// a plain render as for whole images.
TEST(Synthetic, CropsSizeObjectsByFillAndCentreTheFirst) {
  Fixture fx;
  SynthConfig cfg = no_jitter(small_config());
  cfg.width = 96, cfg.height = 80;
  cfg.min_fill = 0.5f, cfg.max_fill = 0.8f;
  cfg.max_objects = 3;
  SyntheticGenerator g(device(), fx.renderer, fx.objects, cfg, 5);
  SynthBatch batch = g.next_batch(12);
  const Eigen::Matrix3d K = batch.camera.K();
  EXPECT_LT((K - crop_K(96, 80)).norm(), 1e-4);
  int firsts = 0;
  for (const auto& info : batch.info)
    for (size_t i = 0; i < info.instances.size(); ++i) {
      const SynthInstance& s = info.instances[i];
      const SynthObject& o = fx.objects[s.object];
      const Eigen::Vector3d c = s.R * o.centre.cast<double>() + s.t;
      const double fill = 2 * K(0, 0) * o.radius / c.norm() / 80;
      EXPECT_GE(fill, 0.5 - 1e-3);
      EXPECT_LE(fill, 0.8 + 1e-3);
      if (i > 0) continue;
      const Eigen::Vector2d q = (K * c).hnormalized();
      EXPECT_NEAR(q.x(), 47.5, 0.1 * 96 + 1e-6);
      EXPECT_NEAR(q.y(), 39.5, 0.1 * 80 + 1e-6);
      ++firsts;
    }
  EXPECT_EQ(firsts, 12);
  const auto t = download(batch);
  const SynthImageInfo& info = batch.info[3];
  const Frame f = render_scene(fx, batch.camera, info);
  const Mismatches n = compare_to_render(f, t, 3, info.instances.size());
  EXPECT_EQ(n.mask, 0);
  EXPECT_EQ(n.uv, 0);
  cfg.min_fill = 0;  // refused: a fill range must be positive
  EXPECT_THROW(SyntheticGenerator(device(), fx.renderer, fx.objects, cfg, 5), std::invalid_argument);
}

// A half turn about the z axis through `c` (as BOP's symmetries_discrete of LM-O's eggbox and glue, whose
// axes pass a little off the origin): S(X) = Rz(pi) (X - c) + c.
Eigen::Matrix4d half_turn_z(const Eigen::Vector3d& c) {
  Eigen::Matrix4d S = Eigen::Matrix4d::Identity();
  const Eigen::Matrix3d R = Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  S.topLeftCorner<3, 3>() = R;
  S.topRightCorner<3, 1>() = c - R * c;
  return S;
}

// The pose that shows model point S(X) where p shows X: p composed with S.
Pose compose(const Pose& p, const Eigen::Matrix4d& S) {
  return {p.R * S.topLeftCorner<3, 3>(), p.t + p.R * S.topRightCorner<3, 1>()};
}

bool same_pose(const Pose& a, const Pose& b) {
  return (a.R - b.R).norm() < 1e-9 && (a.t - b.t).norm() < 1e-6;
}

TEST(Synthetic, CanonicalPoseIsOneForEveryLookAlike) {
  std::mt19937 rng(5);
  std::normal_distribution<double> n01;
  const Eigen::Matrix4d S = half_turn_z({0.1, 0.35, 0});
  // A four-fold symmetry: quarter turns about x, all three non-identity members listed, as BOP does.
  std::vector<Eigen::Matrix4d> quarter(3, Eigen::Matrix4d::Identity());
  for (int k = 0; k < 3; ++k)
    quarter[size_t(k)].topLeftCorner<3, 3>() =
        Eigen::AngleAxisd((k + 1) * M_PI / 2, Eigen::Vector3d::UnitX()).toRotationMatrix();
  int turned = 0;
  const int kPoses = 200;
  for (int i = 0; i < kPoses; ++i) {
    Pose p;
    p.R = Eigen::Quaterniond(n01(rng), n01(rng), n01(rng), n01(rng)).normalized().toRotationMatrix();
    p.t = Eigen::Vector3d(50 * n01(rng), 50 * n01(rng), 800 + 100 * n01(rng));
    const Pose twin = compose(p, S);
    const Pose a = canonical_pose(p, {S}), b = canonical_pose(twin, {S});
    EXPECT_TRUE(same_pose(a, b)) << "pose " << i << ": the look-alikes disagree";
    EXPECT_TRUE(same_pose(a, p) || same_pose(a, twin)) << "pose " << i << ": not one of the look-alikes";
    EXPECT_GE(a.R.trace(), std::max(p.R.trace(), twin.R.trace()) - 1e-12);
    turned += !same_pose(a, p);
    EXPECT_TRUE(same_pose(canonical_pose(p, {}), p));  // asymmetric objects keep their pose
    const Pose q = canonical_pose(p, quarter);
    for (const Eigen::Matrix4d& Q : quarter)
      EXPECT_TRUE(same_pose(canonical_pose(compose(p, Q), quarter), q));
  }
  // Random rotations are turned about half of the time: both branches are taken.
  EXPECT_GT(turned, kPoses / 4);
  EXPECT_LT(turned, 3 * kPoses / 4);
}

TEST(Synthetic, SymmetricObjectsAreDrawnAtTheirCanonicalPoses) {
  Fixture fx;
  const std::vector<Eigen::Matrix4d> syms = {half_turn_z({1, -2, 0})};
  fx.objects[1].symmetries = syms;  // the box; the spheres have none
  std::vector<SynthBatch> batches;
  for (bool canonical : {false, true}) {
    SynthConfig cfg = small_config();
    cfg.canonical_symmetries = canonical;
    SyntheticGenerator g(device(), fx.renderer, fx.objects, cfg, 11);
    batches.push_back(g.next_batch(24));
  }
  int boxes = 0, turned = 0;
  for (size_t b = 0; b < batches[0].info.size(); ++b) {
    const auto &off = batches[0].info[b].instances, &on = batches[1].info[b].instances;
    ASSERT_EQ(off.size(), on.size());  // the same draws: only the symmetric object's pose differs
    for (size_t i = 0; i < off.size(); ++i) {
      ASSERT_EQ(off[i].object, on[i].object);
      const Pose as_sampled{off[i].R, off[i].t}, drawn{on[i].R, on[i].t};
      if (off[i].object != 1) {
        EXPECT_TRUE(same_pose(drawn, as_sampled));
        continue;
      }
      ++boxes;
      EXPECT_TRUE(same_pose(drawn, canonical_pose(as_sampled, syms)));
      turned += !same_pose(drawn, as_sampled);
    }
  }
  EXPECT_GT(boxes, 8);
  EXPECT_GT(turned, 0);  // some sampled poses were not canonical, and were turned
}

}  // namespace
}  // namespace dpod::render
