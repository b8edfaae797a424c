"""Wagner's composite pressure on a wedge (jcmps.scenes.slamming.wagner_composite_cp) and the tap reading of it."""
import math

import numpy as np
import pytest

from jcmps.scenes.slamming import wagner_composite_cp, wagner_tap_cp


def _scales(beta, t, speed=1.0):
    cdot = 0.5 * math.pi * speed / math.tan(math.radians(beta))
    c = cdot * t
    return cdot, c, math.pi * speed**2 * c / (8 * cdot**2)


@pytest.mark.parametrize("beta", [10.0, 20.0, 30.0])
def test_peak_at_the_contact_point_is_wagners_cpmax(beta):
    cdot, c, _ = _scales(beta, 0.02)
    # at x → c the outer and common parts cancel and the inner maximum (ċ/V)² = (π²/4) cot²β remains
    at_c = wagner_composite_cp(np.array([c * (1 - 1e-10)]), 0.02, beta)[0]
    assert at_c == pytest.approx(math.pi**2 / 4 / math.tan(math.radians(beta)) ** 2, rel=1e-4)
    x = np.linspace(0.0, 1.1 * c, 40001)
    cp = wagner_composite_cp(x, 0.02, beta)
    assert cp.max() == pytest.approx(cdot**2, rel=0.02) and cp.max() >= at_c * (1 - 1e-9)
    assert np.all(cp >= 0) and np.all(np.isfinite(cp))


@pytest.mark.parametrize("tau", [0.3, 0.05, 1e-3])
def test_jet_side_inverts_the_inner_parametrisation(tau):
    """Beyond c only the inner solution acts: at x = c + (δ/π)(−ln τ − 4√τ − τ + 5), C_p = (ċ/V)² 4√τ/(1 + √τ)²."""
    beta, t, speed = 20.0, 0.03, 1.5
    cdot, c, delta = _scales(beta, t, speed)
    x = c + delta / math.pi * (-math.log(tau) - 4 * math.sqrt(tau) - tau + 5)
    expected = (cdot / speed) ** 2 * 4 * math.sqrt(tau) / (1 + math.sqrt(tau)) ** 2
    assert wagner_composite_cp(np.array([x]), t, beta, speed)[0] == pytest.approx(expected, rel=1e-9)


def test_far_from_the_jet_root_the_outer_solution_remains():
    """Where c − x ≫ δ the inner and common parts match, leaving 2 (ċ/V) c / √(c² − x²) (δ/c = 0.005 at 10°)."""
    beta, t = 10.0, 0.01
    cdot, c, delta = _scales(beta, t)
    x = np.array([0.0, 0.2 * c, 0.4 * c])
    outer = 2 * cdot * c / np.sqrt(c * c - x * x)
    np.testing.assert_allclose(wagner_composite_cp(x, t, beta), outer, rtol=0.01)
    # and the inner–common mismatch shrinks away from the root: ten times farther (in δ) leaves a smaller error
    near, far = (abs(wagner_composite_cp(np.array([c - k * delta]), t, beta)[0] * np.sqrt(c * c - (c - k * delta) ** 2)
                     / (2 * cdot * c) - 1) for k in (20.0, 200.0))
    assert far < near / 3


def test_tap_reads_the_face_average():
    beta, t = 30.0, np.array([0.0, 0.01, 0.02])
    cdot, c, _ = _scales(beta, 0.02)
    # a very short tap reads the point value; a tap is the mean over its face length (projected by cos β)
    np.testing.assert_allclose(wagner_tap_cp(t[1:], 0.3 * c, 1e-7, beta),
                               [wagner_composite_cp(np.array([0.3 * c]), tt, beta)[0] for tt in t[1:]], rtol=1e-6)
    half = 0.004
    xs = np.linspace(0.5 * c - half * math.cos(math.radians(beta)), 0.5 * c + half * math.cos(math.radians(beta)), 4001)
    mean = np.mean(wagner_composite_cp(xs, 0.02, beta))
    assert wagner_tap_cp([0.02], 0.5 * c, half, beta)[0] == pytest.approx(mean, rel=1e-4)
    assert wagner_tap_cp(t, 0.5 * c, half, beta)[0] == 0.0  # no contact yet


def test_contact_speed_is_wagners():
    from jcmps.scenes.slamming import wagner_contact_speed

    assert wagner_contact_speed(30.0, 2.0) == pytest.approx(math.pi / math.tan(math.radians(30.0)), rel=1e-14)


def test_similarity_profile_recovers_the_profile_of_a_self_similar_signal():
    """Taps at different x reading p = f(x/(ċ t)) all trace f: their mean on the ξ grid is f (to interpolation),
    its peak is f's, and every row agrees with the others where it has samples."""
    from jcmps.validate import similarity_profile

    def f(xi):
        return 7.0 * np.exp(-((xi - 1.0) / 0.15) ** 2)

    cdot, t_end = 2.7, 0.05
    t = np.linspace(0.0, t_end, 4001)
    centres = np.array([0.03, 0.05, 0.08, 0.1])
    signals = [f(x / (cdot * np.maximum(t, 1e-12))) for x in centres]
    grid = np.linspace(1.01 * centres.max() / (cdot * t_end), 1.5, 300)
    mean, rows = similarity_profile(t, signals, centres, cdot, t_end, grid)
    assert rows.shape == (4, 300)
    assert np.max(np.abs(mean - f(grid))) < 1e-3
    assert np.max(mean) == pytest.approx(7.0, rel=1e-3) and grid[np.argmax(mean)] == pytest.approx(1.0, abs=0.01)
    # a grid point no tap reaches before t_end is NaN, not extrapolated
    _, rows_out = similarity_profile(t, signals, centres, cdot, t_end, np.array([0.5 * grid[0]]))
    assert np.isnan(rows_out[-1, 0])
