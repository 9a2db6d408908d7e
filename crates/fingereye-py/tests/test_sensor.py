"""PlateSensor against the CLI (`fingereye sense --json`, same frames, same order) and against the
ground truth of frames rendered outside the project."""

import json
import math
import subprocess

import numpy as np
import pytest

import fingereye as fe

TARE = [f"f{i:03d}_fixed.png" for i in range(40, 45)]


def frames(tags_dir):
    return sorted(p.name for p in tags_dir.glob("f0*.png"))


def sensor(tags_dir):
    return fe.PlateSensor(tags_dir / "camera.toml", tags_dir / "layout.toml")


def test_every_number_matches_the_cli_on_the_shared_frames(tags_dir, cli):
    names = frames(tags_dir)
    assert len(names) == 50
    out = subprocess.run(
        [str(cli), "sense", "--json", "--camera", "camera.toml", "--layout", "layout.toml", *names, "--tare", *TARE],
        cwd=tags_dir,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    lines = [json.loads(line) for line in out.splitlines()]
    assert [line["file"] for line in lines] == names

    s = sensor(tags_dir)
    assert s.tare([fe.load_gray(tags_dir / n) for n in TARE]) == len(TARE)
    valid = 0
    for name, want in zip(names, lines):
        r = s.process(fe.load_gray(tags_dir / name))
        assert r.valid == want["valid"], name
        assert r.mode == want["mode"], name
        assert r.invalid_reason == want["invalid_reason"], name
        assert r.tag_ids.tolist() == [t["id"] for t in want["tags"]], name
        # Exact: the JSON carries each double's shortest round-trip form, and both sides run one code.
        assert r.corners.tolist() == [t["corners"] for t in want["tags"]], name
        assert r.tag_used.tolist() == [t["used"] for t in want["tags"]], name
        assert r.tags_used == want["tags_used"], name
        if want["pose"] is None:
            assert r.pose is None and r.rvec is None and r.tvec is None, name
            continue
        assert r.rvec.tolist() == want["pose"]["rvec"], name
        assert (r.tvec * 1000.0).tolist() == want["pose"]["tvec_mm"], name
        assert r.reproj_rms_px == want["reproj_rms_px"], name
        sigma_t_um = np.sqrt(np.diag(r.pose_covariance)[3:]) * 1e6
        assert np.allclose(sigma_t_um, want["pose_sigma"]["t_um"], rtol=1e-12, atol=0), name
        if want["deformation"] is None:
            assert r.delta_l is None, name
        else:
            valid += 1
            assert (r.delta_l[:3] * 1000.0).tolist() == want["deformation"]["t_mm"], name
            assert r.delta_l[3:].tolist() == want["deformation"]["rot_rad"], name
            assert r.press_depth == -r.delta_l[2]
    # The comparison must cover ΔL, not only poses: the set's README promises valid poses on the clean,
    # lighting and fixed frames at least (30 of 50); the whole set is valid today.
    assert valid >= 30


def test_pose_and_corners_match_the_ground_truth(tags_dir, gt):
    """Known answers made outside the project: the clean frames' poses and corners from gt.json."""
    s = sensor(tags_dir)
    for i in range(10):
        s.reset_tracking()
        r = s.process(fe.load_gray(tags_dir / f"f{i:03d}_clean.png"))
        truth = gt["frames"][i]
        assert r.valid
        # Translation within 50 µm of the truth at ~10 mm range (the CLI's score.py gate is 0.1 mm).
        err_mm = np.linalg.norm(r.tvec * 1000.0 - np.asarray(truth["tvec"]))
        assert err_mm < 0.05, (i, err_mm)
        # Rotation within 5 mrad.
        dr = rotation_between(r.rvec, np.asarray(truth["rvec"]))
        assert dr < 5e-3, (i, dr)
        # Corners: median error under 0.1 px against the independent renderer's corners.
        errs = [
            np.linalg.norm(np.asarray(c) - np.asarray(truth["corners"][tid]), axis=1)
            for tid, c in zip(r.tag_ids.tolist(), r.corners.tolist())
        ]
        assert np.median(np.concatenate(errs)) < 0.1, i


def test_rgb_input_reads_as_its_grey(tags_dir):
    grey = fe.load_gray(tags_dir / "f000_clean.png")
    a, b = sensor(tags_dir), sensor(tags_dir)
    ra = a.process(grey)
    rb = b.process(np.repeat(grey[:, :, None], 3, axis=2))
    assert ra.corners.tolist() == rb.corners.tolist()
    assert ra.tvec.tolist() == rb.tvec.tolist()
    # Colour goes through BT.601 luma rounded to nearest (the rig's and the twin's rule): a tinted copy
    # reads exactly as its grey computed here.
    rng = np.random.default_rng(5)
    tint = np.stack([grey, np.clip(grey.astype(int) + rng.integers(-9, 10, grey.shape), 0, 255), grey // 2], axis=2)
    tint = tint.astype(np.uint8)
    r, g, b = (tint[..., k].astype(np.int64) for k in range(3))
    luma = (299 * r + 587 * g + 114 * b + 500) // 1000
    rt = sensor(tags_dir).process(tint)
    rl = sensor(tags_dir).process(luma.astype(np.uint8))
    assert rt.corners.tolist() == rl.corners.tolist()
    assert rt.tvec.tolist() == rl.tvec.tolist()
    # Non-contiguous views are read in their logical order.
    rc = sensor(tags_dir).process(np.ascontiguousarray(grey.T).T)
    assert rc.corners.tolist() == ra.corners.tolist()


def test_tracking_carries_between_frames(tags_dir):
    s = sensor(tags_dir)
    img = fe.load_gray(tags_dir / "f040_fixed.png")
    assert s.process(img).mode == "acquire"
    second = s.process(img)
    assert second.mode == "track" and second.frame == 1
    s.reset_tracking()
    assert s.process(img).mode == "acquire"


def test_default_layout_and_bad_input(tags_dir, tmp_path):
    # The built-in layout is not the shared set's: no pose, but no error either.
    r = fe.PlateSensor(tags_dir / "camera.toml").process(fe.load_gray(tags_dir / "f000_clean.png"))
    assert not r.valid
    s = sensor(tags_dir)
    assert not s.is_tared and s.image_size == (640, 480)
    with pytest.raises(fe.FingerEyeError, match="640×480"):
        s.process(np.zeros((10, 10), np.uint8))
    with pytest.raises(ValueError, match="shape"):
        s.process(np.zeros((480, 640, 4), np.uint8))
    with pytest.raises(TypeError):
        s.process(np.zeros((480, 640), np.float32))
    with pytest.raises(fe.FingerEyeError, match="valid pose"):
        s.tare([np.zeros((480, 640), np.uint8)])
    assert not s.is_tared
    with pytest.raises(fe.FingerEyeError, match="nope.toml"):
        fe.PlateSensor(tmp_path / "nope.toml")
    bad = tmp_path / "camera.toml"
    bad.write_text((tags_dir / "camera.toml").read_text().replace("fx", "fx_typo", 1))
    with pytest.raises(fe.FingerEyeError):
        fe.PlateSensor(bad)


def rotation_between(rvec_a, rvec_b):
    return np.linalg.norm(rotvec_of(rot(rvec_a).T @ rot(rvec_b)))


def rot(v):
    theta = np.linalg.norm(v)
    if theta < 1e-15:
        return np.eye(3)
    k = v / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * kx + (1 - math.cos(theta)) * kx @ kx


def rotvec_of(r):
    c = max(-1.0, min(1.0, (np.trace(r) - 1) / 2))
    theta = math.acos(c)
    if theta < 1e-12:
        return np.zeros(3)
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return w * theta / (2 * math.sin(theta))
