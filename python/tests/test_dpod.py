"""The Python module against the C++ library: detection on rendered scenes of the bundled demo objects, the
renderer byte for byte against renderer/ (tests/api/render_maps), the detector pose for pose against
`dpod detect`, the metrics against NumPy, the GIL released while the device works, and bad inputs raising.
Run by ctest (python.*) with DPOD_SOURCE_DIR, DPOD_BUILD_DIR and PYTHONPATH set."""
import json
import os
import struct
import subprocess
import threading
import time
import zlib

import numpy as np
import pytest

import dpod

ROOT = os.environ.get("DPOD_SOURCE_DIR", os.path.join(os.path.dirname(__file__), "..", ".."))
BUILD = os.environ.get("DPOD_BUILD_DIR", os.path.join(ROOT, "build"))
ASSETS = os.path.join(ROOT, "assets")
W, H = 160, 128  # the demo model's input size; LineMOD's camera scaled to it (as dpod synth renders)
K = np.array([[572.4114 * W / 640, 0, 325.2611 * W / 640], [0, 573.57043 * H / 480, 242.04899 * H / 480],
              [0, 0, 1]])
OBJECT_IDS = [1, 2, 3, 4]


def look_at_rotation(eye, up=(0.0, 0.0, 1.0)):
    """Model-to-camera rotation of a camera at `eye` (model frame) looking at the origin, `up` up."""
    z = -np.asarray(eye, float) / np.linalg.norm(eye)
    x = np.cross(-np.asarray(up, float), z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def scene_poses(rng, count=2):
    """`count` objects side by side, 450-550 mm away, seen from the upper hemisphere."""
    poses = []
    xs = np.linspace(-100, 100, count) if count > 1 else [0.0]
    for x in xs:
        elevation, azimuth = rng.uniform(0.3, 1.2), rng.uniform(0, 2 * np.pi)
        eye = [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
        t = np.array([x + rng.uniform(-10, 10), rng.uniform(-20, 20), rng.uniform(450, 550)])
        poses.append((look_at_rotation(eye), t))
    return poses


def background(rng):
    """A smooth random colour field with noise: like the procedural backgrounds the demo model saw."""
    coarse = rng.uniform(0, 255, (5, 6, 3))
    ys, xs = np.linspace(0, 4, H), np.linspace(0, 5, W)
    y0, x0 = np.minimum(ys.astype(int), 3), np.minimum(xs.astype(int), 4)
    fy, fx = (ys - y0)[:, None, None], (xs - x0)[None, :, None]
    c = coarse
    img = ((1 - fy) * ((1 - fx) * c[y0][:, x0] + fx * c[y0][:, x0 + 1]) +
           fy * ((1 - fx) * c[y0 + 1][:, x0] + fx * c[y0 + 1][:, x0 + 1]))
    return np.clip(img + rng.normal(0, 8, img.shape), 0, 255)


@pytest.fixture(scope="module")
def device():
    return dpod.Device()


@pytest.fixture(scope="module")
def renderer(device):
    r = dpod.Renderer(device)
    for i in OBJECT_IDS:
        assert r.load_model(os.path.join(ASSETS, "objects", "obj_%06d.gltf" % i), i) == i - 1
    return r


@pytest.fixture(scope="module")
def detector(device):
    return dpod.Detector(device, os.path.join(ASSETS, "demo.dpod"))


def render_scene(renderer, seed, count=2):
    rng = np.random.default_rng(seed)
    models = rng.choice(len(OBJECT_IDS), count, replace=False)
    poses = scene_poses(rng, count)
    maps = renderer.render([(int(m), R, t) for m, (R, t) in zip(models, poses)], K, W, H)
    mask = (maps["instance_id"] > 0)[:, :, None]
    image = np.where(mask, maps["rgb"], background(rng)).astype(np.uint8)
    return image, [(OBJECT_IDS[m], R, t) for m, (R, t) in zip(models, poses)]


def correct_poses(renderer, detections, truth):
    """How many true instances the best detection of their object finds within 10% of the diameter."""
    found = 0
    for obj_id, R, t in truth:
        mine = [d for d in detections if d.object_id == obj_id]
        if not mine:
            continue
        best = max(mine, key=lambda d: d.confidence)
        points = renderer.model_points(obj_id - 1)
        found += dpod.correct(dpod.add(best.R, best.t, R, t, points), renderer.model_diameter(obj_id - 1))
    return found


def test_detect_and_refine_find_the_rendered_objects(renderer, detector, device):
    refiner = dpod.Refiner(device, os.path.join(ASSETS, "demo-refiner.dpod"))
    total = detected = refined = 0
    for seed in range(8):
        image, truth = render_scene(renderer, seed)
        dets = detector.detect(image, K)
        total += len(truth)
        detected += correct_poses(renderer, dets, truth)
        assert refiner.refine(image, K, dets, iterations=10) == len(dets)
        refined += correct_poses(renderer, dets, truth)
    print("ADD-0.1d: detected %d/%d, refined %d/%d" % (detected, total, refined, total))
    # The bundled model finds about 65% unrefined and 88% refined on dpod demo's scenes (assets/README.md).
    assert detected >= 0.5 * total
    assert refined >= 0.75 * total and refined >= detected


def write_png(path, rgb):
    """An 8-bit RGB PNG with zlib alone (no imaging library needed)."""
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[y].tobytes() for y in range(h))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)) +
                chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def test_detect_matches_the_command_line(renderer, detector, tmp_path):
    image, _ = render_scene(renderer, 11)
    folder = tmp_path / "rgb"
    folder.mkdir()
    write_png(folder / "000000.png", image)
    camera = {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2], "width": W, "height": H}
    (tmp_path / "camera.json").write_text(json.dumps(camera))
    subprocess.run([os.path.join(BUILD, "dpod"), "detect", "--model", os.path.join(ASSETS, "demo.dpod"),
                    "--image", str(folder / "000000.png"), "--camera", str(tmp_path / "camera.json"),
                    "--json", str(tmp_path / "out.json")], check=True, stdout=subprocess.DEVNULL)
    cli = json.loads((tmp_path / "out.json").read_text())["images"][0]["detections"]
    mine = detector.detect(image, K)
    bgr = detector.detect(np.ascontiguousarray(image[:, :, ::-1]), K, bgr=True)
    assert len(mine) == len(cli) > 0 and len(bgr) == len(mine)
    for d, c, b in zip(mine, cli, bgr):
        assert d.object_id == c["obj_id"] and d.correspondences == c["correspondences"]
        np.testing.assert_allclose(d.R.ravel(), c["cam_R_m2c"], atol=1e-6)
        np.testing.assert_allclose(d.t, c["cam_t_m2c"], atol=1e-4)
        assert d.confidence == pytest.approx(c["confidence"]) and tuple(c["bbox"]) == d.box
        np.testing.assert_array_equal(b.t, d.t)
        assert d.image_points.shape == (d.correspondences, 2) and d.model_points.shape == (d.correspondences, 3)
    assert detector.last_times["total"] > 0


def test_render_matches_the_cpp_renderer_byte_for_byte(renderer, tmp_path):
    rng = np.random.default_rng(5)
    poses = scene_poses(rng, 3)
    models = [2, 0, 3]
    maps = renderer.render([(m, R, t) for m, (R, t) in zip(models, poses)], K, W + 3, H - 5)
    args = [os.path.join(BUILD, "tests", "render_maps"), str(tmp_path / "maps.bin"), str(W + 3), str(H - 5)]
    args += ["%.17g" % v for v in (K[0, 0], K[1, 1], K[0, 2], K[1, 2])]
    for m, (R, t) in zip(models, poses):
        args += [os.path.join(ASSETS, "objects", "obj_%06d.gltf" % OBJECT_IDS[m]), str(OBJECT_IDS[m])]
        args += ["%.17g" % v for v in list(R.ravel()) + list(t)]
    subprocess.run(args, check=True)
    raw = (tmp_path / "maps.bin").read_bytes()
    mine = b"".join(maps[k].tobytes() for k in ("rgb", "depth", "object_id", "instance_id", "uv", "xyz"))
    assert len(raw) == len(mine) and raw == mine
    assert maps["rgb"].shape == (H - 5, W + 3, 3) and maps["rgb"].dtype == np.uint8
    assert maps["uv"].shape == (H - 5, W + 3, 2) and maps["xyz"].dtype == np.float32
    assert set(np.unique(maps["instance_id"])) == {0, 1, 2, 3}
    # Object ids are the ones given to load_model.
    for k, m in enumerate(models):
        assert set(np.unique(maps["object_id"][maps["instance_id"] == k + 1])) == {OBJECT_IDS[m]}


def test_metrics_match_numpy(renderer):
    rng = np.random.default_rng(2)
    points = renderer.model_points(0)
    (R, t), (R2, t2) = scene_poses(rng, 2)
    a, b = points @ R.T + t, points @ R2.T + t2
    assert dpod.add(R, t, R2, t2, points) == pytest.approx(np.linalg.norm(a - b, axis=1).mean(), rel=1e-5)
    sample = points[::7]
    # ADD-S: over the true pose's points, the distance to the nearest point under the estimate.
    d2 = (((sample @ R2.T + t2)[:, None] - (sample @ R.T + t)[None]) ** 2).sum(-1)
    assert dpod.adds(R, t, R2, t2, sample) == pytest.approx(np.sqrt(d2.min(1)).mean(), rel=1e-4)
    angle = np.degrees(np.arccos(np.clip((np.trace(R.T @ R2) - 1) / 2, -1, 1)))
    assert dpod.rotation_error_deg(R, R2) == pytest.approx(angle, abs=1e-6)
    assert dpod.translation_error_mm(t, t2) == pytest.approx(np.linalg.norm(t - t2))
    assert dpod.correct(9.9, 100) and not dpod.correct(10.0, 100)


def test_the_gil_is_released_while_detecting(renderer, detector):
    image, _ = render_scene(renderer, 3)
    start = time.perf_counter()
    detector.detect(image, K)
    alone = time.perf_counter() - start
    worker = threading.Thread(target=lambda: [detector.detect(image, K) for _ in range(3)])
    gaps, last = [], time.perf_counter()
    worker.start()
    while worker.is_alive():
        now = time.perf_counter()
        gaps.append(now - last)
        last = now
    # Holding the GIL, the detections would stop this loop for a whole detect() each.
    assert len(gaps) > 100 and max(gaps) < 0.5 * alone + 0.01, (max(gaps), alone)


def test_bad_inputs_raise(device, detector, renderer, tmp_path):
    image = np.zeros((H, W, 3), np.uint8)
    with pytest.raises(ValueError, match="H x W x 3 uint8"):
        detector.detect(image.astype(np.float32), K)
    with pytest.raises(ValueError, match="H x W x 3 uint8"):
        detector.detect(image[:, :, 0], K)
    with pytest.raises(ValueError, match="3x3 float"):
        detector.detect(image, K[:2])
    with pytest.raises(ValueError, match="3x3 float"):
        detector.detect(image, K.astype(int))
    with pytest.raises(dpod.Error, match="last row"):
        detector.detect(image, np.eye(3) * 2)
    with pytest.raises(dpod.Error, match="image size 0x0"):
        detector.detect(np.zeros((0, 0, 3), np.uint8), K)
    with pytest.raises(dpod.Error, match="nothing.dpod"):
        dpod.Detector(device, str(tmp_path / "nothing.dpod"))
    with pytest.raises(dpod.Error, match="demo.dpod: not a zoom model"):
        dpod.Detector(device, os.path.join(ASSETS, "demo.dpod"), zoom=os.path.join(ASSETS, "demo.dpod"))
    (tmp_path / "corrupt.dpod").write_bytes(b"DPODNET\x00" + os.urandom(200))
    with pytest.raises(dpod.Error, match="corrupt.dpod"):
        dpod.Detector(device, str(tmp_path / "corrupt.dpod"))
    with pytest.raises(dpod.Error, match="no model 9"):
        renderer.render([(9, np.eye(3), np.array([0.0, 0, 500]))], K, W, H)
    with pytest.raises(ValueError, match=r"\(model, R, t\)"):
        renderer.render([(0, np.eye(3))], K, W, H)
    with pytest.raises(dpod.Error, match="size 0x10"):
        renderer.render([], K, 0, 10)
    with pytest.raises(dpod.Error, match="missing.gltf"):
        renderer.load_model(str(tmp_path / "missing.gltf"))
    with pytest.raises(ValueError, match="N x 3 float"):
        dpod.add(np.eye(3), np.zeros(3), np.eye(3), np.zeros(3), np.zeros((4, 2)))
    # A transposed (non-contiguous) image is taken as the same pixels, not refused or misread.
    rgb, _ = render_scene(renderer, 4)
    flipped = np.ascontiguousarray(rgb.transpose(1, 0, 2)).transpose(1, 0, 2)
    a, b = detector.detect(rgb, K), detector.detect(flipped, K)
    assert [d.object_id for d in a] == [d.object_id for d in b]
    assert all(np.array_equal(x.t, y.t) for x, y in zip(a, b))
