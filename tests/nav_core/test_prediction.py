"""The predictive average, eq. (13), and the decaying weight, eq. (14), vs scipy quad."""

import math
import warnings
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from nav_core import Params, Variant, params_for, social_forces
from nav_core.forces import sfm_force, tsfm_force


def reference(variant: Variant, d, v, params: Params) -> np.ndarray:
    """Adaptive quad of eq. (13)/(14) in τ, written from the paper's formulas.

    The integrand is built from scratch here (not from nav_core), with the
    physical prediction d(τ) = d − v τ; break points at closest approach and the
    PTTC minimum help quad with the peak.
    """
    decay = params.weighting == "decay"
    horizon = 40.0 if decay else params.t_h
    d, v = np.asarray(d, float), np.asarray(v, float)

    def f(tau, j):
        dt = d - v * tau
        r = math.hypot(*dt)
        if variant.uses_pttc:
            rate = dt @ v
            mag = math.exp(-(r * r / rate - params.t_cr) / params.beta_t) if rate > 0 else 0.0
        else:
            mag = params.alpha * math.exp(-r / params.beta)
        weight = math.exp(-tau) if decay else 1.0 / horizon
        return weight * mag * dt[j] / r

    w = math.hypot(*v)
    e = v / w
    a0, h = d @ e, abs(d[0] * e[1] - d[1] * e[0])
    # Features sit at closest approach (τ = a0/w) on the miss-distance scale h/w.
    marks = [a0 / w, (a0 - h) / w] + [a0 / w + s * 10.0**k * h / w
                                       for k in range(5) for s in (-1, 1)]
    points = sorted({t for t in marks if 0 < t < horizon}) or None
    return np.array([quad(f, 0.0, horizon, args=(j,), points=points, limit=400,
                          epsabs=1e-14, epsrel=1e-12)[0] for j in range(2)])


def random_states(rng, n, near_collision, speeds=(0.3, 4.0)):
    out = []
    for _ in range(n):
        if near_collision:
            # Heading almost straight at the robot: miss distance 1 µm … 1 m,
            # still 5 cm … 6 m apart along track.
            phi = rng.uniform(0, 2 * math.pi)
            v = rng.uniform(*speeds) * np.array([math.cos(phi), math.sin(phi)])
            e = v / np.linalg.norm(v)
            n_ = np.array([-e[1], e[0]]) * rng.choice([-1, 1])
            d = rng.uniform(0.05, 6.0) * e + 10 ** rng.uniform(-6, 0) * n_
        else:
            d, v = rng.uniform(-8, 8, 2), rng.uniform(-3, 3, 2)
        out.append((d, v))
    return out


@pytest.mark.parametrize("weighting", ["uniform", "decay"])
@pytest.mark.parametrize("variant", [Variant.PSFM, Variant.PTSFM])
@pytest.mark.parametrize("near_collision", [False, True])
def test_against_quad(variant, weighting, near_collision):
    params = Params(weighting=weighting)
    # crc32, not hash(): str hashes change with each interpreter (PYTHONHASHSEED), the cases must not.
    rng = np.random.default_rng(zlib.crc32(f"{variant.value}/{weighting}/{near_collision}".encode()))
    states = random_states(rng, 60, near_collision)
    d = np.array([s[0] for s in states])
    v = np.array([s[1] for s in states])
    got = social_forces(variant, d, v, params)  # one vectorized call
    worst = 0.0
    for k, (dk, vk) in enumerate(states):
        ref = reference(variant, dk, vk, params)
        norm = np.linalg.norm(ref)
        if norm < 1e-9:  # nothing to be relative to: absolute check
            assert np.linalg.norm(got[k] - ref) < 1e-9
            continue
        worst = max(worst, np.linalg.norm(got[k] - ref) / norm)
    assert worst < 1e-6


@pytest.mark.parametrize("weighting", ["uniform", "decay"])
@pytest.mark.parametrize("variant", [Variant.PSFM, Variant.PTSFM])
def test_slow_pairs_near_collision_against_quad(variant, weighting):
    # 3 mm/s … 0.3 m/s: eq. (14)'s e^{−τ} then falls off within centimetres of a₀.
    params = Params(weighting=weighting)
    rng = np.random.default_rng(zlib.crc32(f"slow/{variant.value}/{weighting}".encode()))
    states = random_states(rng, 60, True, speeds=(0.003, 0.3))
    got = social_forces(variant, np.array([s[0] for s in states]), np.array([s[1] for s in states]), params)
    for k, (dk, vk) in enumerate(states):
        ref = reference(variant, dk, vk, params)
        assert np.linalg.norm(got[k] - ref) <= 1e-6 * np.linalg.norm(ref) + 1e-9, (dk, vk, got[k], ref)


def test_peak_near_collision_is_large_and_accurate():
    # 0.5 m ahead, 1 mm off the line, closing at 2 m/s: the TSFM peak e^{12.5} is hit.
    params = Params()
    d, v = np.array([[0.5, 0.001]]), np.array([[2.0, 0.0]])
    got = social_forces(Variant.PTSFM, d, v, params)[0]
    ref = reference(Variant.PTSFM, d[0], v[0], params)
    assert np.linalg.norm(ref) > 1e3
    np.testing.assert_allclose(got, ref, rtol=1e-6)


@settings(max_examples=40, deadline=None)
@given(st.floats(0.5, 10), st.floats(-1, 1), st.floats(0.1, 3), st.sampled_from([Variant.PSFM, Variant.PTSFM]))
def test_short_horizon_recovers_instantaneous_law(a, b, speed, variant):
    d, v = np.array([[a, b]]), np.array([[speed, 0.3]])
    law = (lambda x: tsfm_force(x, v, Params())) if variant.uses_pttc else (lambda x: sfm_force(x, Params()))
    inst = law(d)[0]
    assert np.array_equal(social_forces(variant, d, v, Params(t_h=0.0))[0], inst)
    t_h = 1e-6
    near = social_forces(variant, d, v, Params(t_h=t_h))[0]
    # The average over a horizon this short is the law at its midpoint d - v t_h/2, to
    # O(t_h² f''): TSFM's steep exp(-t_c/β_T) moves it by ~1e-5 relative from f(0) already.
    mid = law(d - v * t_h / 2)[0]
    np.testing.assert_allclose(near, mid, rtol=0, atol=1e-7 * (1 + np.linalg.norm(inst)))


def test_prediction_sign_is_physical():
    # Pedestrian 4 m ahead walking toward the robot: the prediction brings it
    # closer, so the averaged SFM force must exceed the instantaneous one (with
    # the paper's printed + v τ it would shrink).
    d, v = np.array([[4.0, 0.5]]), np.array([[1.5, 0.0]])  # v_rel = u_ped − v_robot
    inst = np.linalg.norm(social_forces(Variant.SFM, d, v, Params()))
    pred = np.linalg.norm(social_forces(Variant.PSFM, d, v, Params()))
    assert pred > inst


def test_constant_relative_position_gives_instantaneous_force():
    d, v = np.array([[2.0, 1.0]]), np.zeros((1, 2))
    inst = social_forces(Variant.SFM, d, v, Params())
    np.testing.assert_allclose(social_forces(Variant.PSFM, d, v, Params()), inst)
    decay = social_forces(Variant.PSFM, d, v, Params(weighting="decay"))
    np.testing.assert_allclose(decay, inst * (1 - math.exp(-40.0)))


def test_ptsfm_force_fades_before_closest_approach():
    # Pedestrian 1 m to the side, 0.6 m ahead along the relative motion, closing at
    # 1.5 m/s: closest approach in 0.4 s, after which the TSFM law is 0. The uniform
    # average over T_h = 2 s is then at most the 0.4 s share of the peak, so PTSFM
    # pushes less than TSFM while passing (why its T_p trails PSFM's in simulation).
    d, v = np.array([[0.6, 1.0]]), np.array([[1.5, 0.0]])
    tsfm = np.linalg.norm(social_forces(Variant.TSFM, d, v, Params()))
    ptsfm = np.linalg.norm(social_forces(Variant.PTSFM, d, v, Params()))
    t_ca = 0.6 / 1.5
    peak = math.exp(-(2 * 1.0 / 1.5 - 2.5) / 0.2)  # PTTC minimum 2h/w at a = h
    assert ptsfm <= t_ca / 2.0 * peak
    assert ptsfm < 0.5 * tsfm


@pytest.mark.parametrize("weighting", ["uniform", "decay"])
@pytest.mark.parametrize("variant", [Variant.PSFM, Variant.PTSFM])
@pytest.mark.parametrize("miss", [0.0, 1e-12, 1e-9])
def test_exact_collision_course_is_within_the_miss_distance_floor(variant, weighting, miss):
    # h = 0 (and h below the floor of 1e-7 L) is integrated at the floored miss distance:
    # still within a few 1e-7 of the exact average, and finite.
    params = Params(weighting=weighting)
    for d0, speed in ((3.0, 2.0), (0.5, 1.0), (1.0, 0.5)):
        d, v = np.array([d0, miss]), np.array([speed, 0.0])
        got = social_forces(variant, d[None], v[None], params)[0]
        ref = reference(variant, d, v, params)
        assert np.linalg.norm(got - ref) < 5e-7 * np.linalg.norm(ref), (d, v, got, ref)


@pytest.mark.parametrize("variant", [Variant.PSFM, Variant.PTSFM])
def test_a_pedestrian_abreast_or_on_a_collision_course_gives_finite_forces_without_warnings(variant):
    # a₀ ≈ 0 (abreast now), h = 0 (dead on), tiny relative speeds: no overflow, no NaN.
    params = Params()
    cases = [(a0, h, w) for a0 in (0.0, 1e-310, 1e-300, 1e-20, 1.0)
             for h in (0.0, 1e-300, 1e-9, 1.0, 50.0) for w in (2e-9, 1e-3, 2.0)]
    d = np.array([[a0, h] for a0, h, _ in cases])
    v = np.array([[w, 0.0] for *_, w in cases])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        f = social_forces(variant, d, v, params)
    assert np.isfinite(f).all()
    ahead_on_course = (d[:, 0] >= 1.0) & (d[:, 1] <= 1e-9) & (v[:, 0] >= 2.0)
    assert (np.abs(f[ahead_on_course, 0]) > 1.0).all()  # a closing pedestrian still pushes


@pytest.mark.parametrize("variant", [Variant.PSFM, Variant.PTSFM])
@pytest.mark.parametrize("weighting", ["uniform", "decay"])
@pytest.mark.parametrize("cap", [np.inf, 300.0])
def test_the_compiled_average_is_the_numpy_one_bit_for_bit(variant, weighting, cap):
    # nav_core.pred_kernel (the batches' path) against this module's numpy version, over
    # near and far pairs, slow and fast, head-on collision courses and pairs abreast.
    import dataclasses

    from nav_core.prediction import predicted_force

    rng = np.random.default_rng([len(weighting), int(variant.uses_pttc)])
    p = dataclasses.replace(params_for(variant), weighting=weighting, force_cap=cap)
    d = rng.normal(size=(600, 2)) * rng.choice([0.01, 0.5, 3.0, 20.0], (600, 1))
    v = rng.normal(size=(600, 2)) * rng.choice([0.01, 0.3, 1.5], (600, 1))
    d[:40] = v[:40] * -rng.uniform(0.1, 5, (40, 1))
    d[40:60, 0] = 1e-300
    want = predicted_force(variant, d, v, p)
    np.testing.assert_array_equal(predicted_force(variant, d, v, p, compiled=True), want)
    # a pair at rest relative to the robot leaves the whole call to numpy: the same again
    v[5] = 0.0
    np.testing.assert_array_equal(predicted_force(variant, d, v, p, compiled=True),
                                  predicted_force(variant, d, v, p))


@pytest.mark.parametrize("variant", [Variant.SFM, Variant.TSFM])
@pytest.mark.parametrize("cap", [np.inf, 300.0])
def test_the_compiled_plain_laws_are_the_numpy_ones_bit_for_bit(variant, cap):
    import dataclasses

    rng = np.random.default_rng(int(variant.uses_pttc))
    p = dataclasses.replace(params_for(variant), force_cap=cap)
    d = rng.normal(size=(3, 400, 2)) * rng.choice([0.01, 0.5, 3.0, 20.0], (3, 400, 1))
    v = rng.normal(size=(3, 400, 2)) * rng.choice([0.0, 0.01, 0.3, 1.5], (3, 400, 1))
    d[0, :20] = v[0, :20] * -rng.uniform(0.1, 5, (20, 1))  # head-on
    d[1, :5] = 0.0  # on top of the robot: no direction
    np.testing.assert_array_equal(social_forces(variant, d, v, p, compiled=True),
                                  social_forces(variant, d, v, p))
