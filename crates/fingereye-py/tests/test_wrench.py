"""WrenchModel against the model file's own numbers: F = K·ΔL + b (+ Q·φ(ΔL)), units converted."""

import itertools

import numpy as np
import pytest

import fingereye as fe

HEADER = 'format = "fingereye-wrench-model"\nversion = 1\nkind = "{kind}"\n'
UNITS = '[units]\ntranslation = "{t}"\nrotation = "{r}"\nforce = "{f}"\ntorque = "{tq}"\n'


def rows(m):
    return "[\n" + "".join("    [" + ", ".join(repr(float(v)) for v in r) + "],\n" for r in m) + "]"


def model_file(path, k, b, q=None, units=("m", "rad", "N", "N*m")):
    text = HEADER.format(kind="quadratic" if q is not None else "linear")
    text += "k = " + rows(k) + "\nb = [" + ", ".join(repr(float(v)) for v in b) + "]\n"
    if q is not None:
        text += "q = " + rows(q) + "\n"
    text += UNITS.format(t=units[0], r=units[1], f=units[2], tq=units[3])
    path.write_text(text)
    return path


def features(dl):
    """The 21 products ΔL_i·ΔL_j, i ≤ j, row-major (the model file's documented column order)."""
    return np.array([dl[i] * dl[j] for i, j in itertools.combinations_with_replacement(range(6), 2)])


def test_linear_si_model(tmp_path):
    rng = np.random.default_rng(7)
    k = rng.normal(size=(6, 6)) * 100
    b = rng.normal(size=6)
    m = fe.WrenchModel.load(model_file(tmp_path / "m.toml", k, b))
    assert not m.is_quadratic
    assert np.array_equal(m.k, k) and np.array_equal(m.b, b)
    for _ in range(20):
        dl = rng.normal(size=6) * 1e-4
        assert np.allclose(m.wrench(dl), k @ dl + b, rtol=1e-12, atol=1e-15)


def test_millimetre_file_is_converted_to_si(tmp_path):
    rng = np.random.default_rng(8)
    k_file = rng.normal(size=(6, 6))  # mN per mm / per mrad, mN·m per mm / per mrad
    b_file = rng.normal(size=6)  # mN, mN·m
    m = fe.WrenchModel.load(model_file(tmp_path / "m.toml", k_file, b_file, units=("mm", "mrad", "mN", "mN*m")))
    dl_si = rng.normal(size=6) * 1e-4
    dl_file = dl_si * 1e3  # m → mm, rad → mrad
    f_si = (k_file @ dl_file + b_file) * 1e-3  # mN → N, mN·m → N·m
    assert np.allclose(m.wrench(dl_si), f_si, rtol=1e-12, atol=1e-18)


def test_quadratic_model(tmp_path):
    rng = np.random.default_rng(9)
    k, b, q = rng.normal(size=(6, 6)), rng.normal(size=6), rng.normal(size=(6, 21))
    m = fe.WrenchModel.load(model_file(tmp_path / "q.toml", k, b, q))
    assert m.is_quadratic
    dl = rng.normal(size=6) * 1e-2
    assert np.allclose(m.wrench(dl), k @ dl + b + q @ features(dl), rtol=1e-12, atol=1e-15)


def test_reference_round_trip_and_sensor_units(tmp_path):
    ref = fe.WrenchModel.reference()
    path = tmp_path / "ref.toml"
    path.write_text(ref.to_toml())
    again = fe.WrenchModel.load(path)
    assert np.array_equal(again.k, ref.k)
    # The paper's reference plate: 740 N/m along the normal, so a 1 mm press reads 0.74 N.
    f = ref.wrench(np.array([0, 0, -1e-3, 0, 0, 0]))
    assert f[2] == pytest.approx(-0.74, rel=1e-12)
    # A plain sequence works as well as an array.
    assert ref.wrench([0, 0, -1e-3, 0, 0, 0]).tolist() == f.tolist()


def test_bad_input(tmp_path):
    with pytest.raises(ValueError, match="not 6"):
        fe.WrenchModel.reference().wrench(np.zeros(5))
    with pytest.raises(fe.FingerEyeError, match="units.translation"):
        fe.WrenchModel.load(model_file(tmp_path / "u.toml", np.eye(6), np.zeros(6), units=("in", "rad", "N", "N*m")))
    with pytest.raises(fe.FingerEyeError):
        fe.WrenchModel.load(tmp_path / "missing.toml")
