"""``compressor-fmu bearings`` (harness/bearings.py): static equilibrium, K and C of the film laws.

Checked on the command's JSON: the film force at the reported displacement balances the load;
K and C against finite differences of the law taken here (another step, one-sided pairs) and,
for the short law, C against its closed form and S / attitude against the short-bearing
closed forms; the parameter file it writes loads as the linear law's K and C.
"""

import json
import math

import numpy as np
import pytest

from compressor_dynamics import film, parameters, reynolds
from compressor_dynamics_harness import bearings
from compressor_dynamics_harness.cli import main


@pytest.fixture(scope="module")
def cli_result(tmp_path_factory):
    d = tmp_path_factory.mktemp("bearings")
    js, toml = d / "b.json", d / "b.toml"
    rc = main(["bearings", "--json", str(js), "--write-params", str(toml)])
    assert rc == 0
    return json.loads(js.read_text()), toml


@pytest.fixture(scope="module")
def short_result():
    return bearings.analyse(law="short")


def _law(r, law, omega):
    R, L, c, mu = r["diameter_m"] / 2, r["length_m"], r["clearance_m"], r["viscosity_Pa_s"]
    if law == "short":
        return lambda ex, ey, vx, vy: film.film_short(ex, ey, vx, vy, omega, 0.0, R, L, c, mu)
    table = reynolds.impedance_table(L / (2 * R))
    return lambda ex, ey, vx, vy: film.film_finite(ex, ey, vx, vy, omega, 0.0, R, L, c, mu, table)


def _fd(law, ex, ey, c, omega):
    # Richardson-extrapolated central differences with steps 4x the command's
    eps = math.hypot(ex, ey) / c
    K, C = np.empty((2, 2)), np.empty((2, 2))
    for j in range(2):
        for M, (f0, h) in ((K, (lambda d: law(ex + d[0], ey + d[1], 0, 0), 4e-5 * c * (1 - eps))),
                           (C, (lambda d: law(ex, ey, d[0], d[1]), 4e-5 * c * (1 - eps) * omega))):
            e = np.zeros(2)
            e[j] = 1.0
            d1 = (np.array(f0(h * e)[:2]) - np.array(f0(-h * e)[:2])) / (2 * h)
            d2 = (np.array(f0(2 * h * e)[:2]) - np.array(f0(-2 * h * e)[:2])) / (4 * h)
            M[:, j] = -(4 * d1 - d2) / 3
    return K, C


@pytest.mark.parametrize("which", ["finite", "short"])
def test_equilibrium_and_linearisation(which, cli_result, short_result):
    res = cli_result[0] if which == "finite" else short_result
    omega = res["speed_rpm"] * 2 * math.pi / 60
    p = parameters.preset("kurka2012")
    assert set(res["bearings"]) == {"primary", "secondary", "eccentric"}
    for b, r in res["bearings"].items():
        assert r["law"] == which
        for key in ("load_N", "sommerfeld", "eccentricity_ratio", "attitude_angle_deg", "min_film_um",
                    "friction_torque_Nm", "friction_power_W", "max_pressure_Pa", "stiffness_N_per_m", "damping_Ns_per_m"):
            assert key in r
        law = _law(r, which, omega)
        ex, ey = r["displacement_m"]
        c = r["clearance_m"]
        assert c == p.bearings[b].clearance
        fx, fy, tj, ts, hmin, pmax = law(ex, ey, 0.0, 0.0)
        # force balance: the film force equals the load, along the reported direction
        a = math.radians(r["load_direction_deg"])
        assert math.hypot(fx - r["load_N"] * math.cos(a), fy - r["load_N"] * math.sin(a)) < 1e-9 * r["load_N"]
        eps = math.hypot(ex, ey) / c
        assert r["eccentricity_ratio"] == pytest.approx(eps, rel=1e-12)
        assert r["min_film_um"] == pytest.approx(1e6 * c * (1 - eps), rel=1e-12)
        assert r["friction_power_W"] == pytest.approx(r["friction_torque_Nm"] * omega, rel=1e-12)
        assert r["friction_torque_Nm"] > 0 and r["max_pressure_Pa"] > 0
        N = omega / (2 * math.pi)
        S = r["viscosity_Pa_s"] * N * r["length_m"] * r["diameter_m"] / r["load_N"] * (r["diameter_m"] / 2 / c) ** 2
        assert r["sommerfeld"] == pytest.approx(S, rel=1e-12)
        K, C = np.array(r["stiffness_N_per_m"]), np.array(r["damping_Ns_per_m"])
        Kf, Cf = _fd(law, ex, ey, c, omega)
        np.testing.assert_allclose(K, Kf, rtol=0, atol=1e-5 * np.abs(Kf).max())
        np.testing.assert_allclose(C, Cf, rtol=0, atol=1e-5 * np.abs(Cf).max())
        # the film's damping is symmetric (reciprocity of the Reynolds operator) and positive definite:
        # exactly for the closed form, to the table's interpolation accuracy (0.5 %) for the finite law
        assert abs(C[0, 1] - C[1, 0]) < (1e-9 if which == "short" else 5e-3) * np.abs(C).max()
        assert np.linalg.eigvalsh(0.5 * (C + C.T)).min() > 0
        if which == "short":
            R, L = r["diameter_m"] / 2, r["length_m"]
            W, phi, S_short = film.short_steady(eps, omega, R, L, c, r["viscosity_Pa_s"])
            assert r["load_N"] == pytest.approx(W, rel=1e-9)
            assert r["sommerfeld"] == pytest.approx(S_short, rel=1e-9)
            assert r["attitude_angle_deg"] == pytest.approx(math.degrees(phi), abs=1e-6)
            # C = -dF/dw = mu R L^3/c^3 * (integrals of n n^T / H^3 over the loaded half), closed form
            phi_e = math.atan2(ey, ex)
            wb = omega / 2
            wr, wt = 0.0, -wb * eps * c
            ia, ib, ic = film._half_sommerfeld_integrals(eps, math.atan2(wt, wr))
            rot = np.array([[math.cos(phi_e), -math.sin(phi_e)], [math.sin(phi_e), math.cos(phi_e)]])
            Cc = r["viscosity_Pa_s"] * R * L**3 / c**3 * rot @ np.array([[ia, ib], [ib, ic]]) @ rot.T
            np.testing.assert_allclose(C, Cc, rtol=0, atol=1e-7 * np.abs(Cc).max())


def test_the_finite_film_at_the_papers_loads(cli_result):
    # issue 15: the journals' RMS loads put a real film at eps ~ 0.8-0.9, a minimum film of
    # 1.4-2.4 um, an order of magnitude stiffer than Table 2
    res = cli_result[0]
    for b, r in res["bearings"].items():
        assert 0.75 < r["eccentricity_ratio"] < 0.92, b
        assert 1.2 < r["min_film_um"] < 2.6, b
        K, K2 = np.array(r["stiffness_N_per_m"]), np.array(r["table2_stiffness_N_per_m"])
        assert np.linalg.norm(K) > 3 * np.linalg.norm(K2)


def test_written_parameter_file_is_the_linear_law(cli_result):
    res, toml = cli_result
    p = parameters.load(toml)
    for b, r in res["bearings"].items():
        np.testing.assert_array_equal(p.bearings[b].stiffness[:2, :2], np.array(r["stiffness_N_per_m"]))
        np.testing.assert_array_equal(p.bearings[b].damping[:2, :2], np.array(r["damping_Ns_per_m"]))
        assert getattr(p.bearings[b], "law", "linear") == "linear"
    ref = parameters.preset("kurka2012")
    for b in ("piston_skirt", "piston_top"):
        np.testing.assert_array_equal(p.bearings[b].stiffness, ref.bearings[b].stiffness)
        np.testing.assert_array_equal(p.bearings[b].damping, ref.bearings[b].damping)


def test_load_and_settings(short_result):
    base = short_result["bearings"]["primary"]
    res = bearings.analyse(law="short", loads={"primary": 2 * base["load_N"]},
                           settings=[("bearing.primary.viscosity", "5.7e-3"), ("bearing.secondary.clearance", "20e-6")])
    r = res["bearings"]["primary"]
    assert r["load_N"] == 2 * base["load_N"] and r["viscosity_Pa_s"] == 5.7e-3
    # twice the load at twice the viscosity: the same Sommerfeld number, so the same eps
    assert r["sommerfeld"] == pytest.approx(base["sommerfeld"], rel=1e-12)
    assert r["eccentricity_ratio"] == pytest.approx(base["eccentricity_ratio"], rel=1e-9)
    assert res["bearings"]["secondary"]["clearance_m"] == 20e-6


@pytest.mark.parametrize("argv, message", [
    (["--load", "primary=-5"], "--load primary must be a finite number > 0"),
    (["--load", "crank=100"], "unknown journal bearing"),
    (["--load", "primary"], "expected NAME=NEWTONS"),
    (["--set", "bearing.primary.viscosity=0"], "bearing.primary.viscosity must be"),  # ours or the library's once it has the parameter
    (["--set", "bearing.primary.length=0.1"], "L/D"),
    (["--set", "rotor.mas=1"], "unknown parameter"),
    (["--set", "bearing.eccentric.law=long"], "bearing.eccentric.law must be one of"),
    (["--write-params", "x.json"], "must end in .toml"),
])
def test_bad_inputs_are_named(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["bearings", *argv]) == 1
    err = capsys.readouterr().err
    assert message in err, err
    assert not list(tmp_path.iterdir())  # nothing half-written


def test_unknown_law_is_refused(capsys):
    with pytest.raises(SystemExit):
        main(["bearings", "--law", "long"])
    assert "invalid choice" in capsys.readouterr().err
