"""The impact fit against exact ballistic hops: two parabolas of known g meeting the plate."""

import math

import numpy as np
import pytest

from ballplate.control.hop_fit import fit_impact, plate_at
from ballplate.core.config import G

FRAME = 1.0 / 60.0


def hop_sightings(t_i, v_in, v_out, plate_z=0.0, plate_vz=0.0, phase=0.004, n_before=8, n_after=4,
                  noise=0.0, seed=0):
    """Sightings (t, ball z, plate z, plate vz) of a ball that meets a plate moving at constant speed at
    ``t_i`` (the plate at ``plate_z`` then), falling at ``v_in`` before and rising at ``v_out`` after."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(-n_before, n_after):
        t = t_i + phase + k * FRAME
        d = t - t_i
        v = v_in if d < 0.0 else v_out
        pz = plate_z + plate_vz * d
        out.append((t, plate_z + v * d - 0.5 * G * d * d + noise * rng.standard_normal(), pz, plate_vz))
    return out


def test_exact_hops_give_the_impact_time_and_both_speeds():
    # a still plate; the rebound's prior agrees with the truth (e = 0.6 / 0.7)
    seen = hop_sightings(0.5, -0.7, 0.6)
    fit = fit_impact(seen, 0.5 + 0.02, 0.03, 0.6 / 0.7, 1e-6, 0.05)
    assert fit.t == pytest.approx(0.5, abs=2e-4)
    assert fit.v_in == pytest.approx(-0.7, abs=2e-3)
    assert fit.v_out == pytest.approx(0.6, abs=2e-3)
    assert fit.plate_z == pytest.approx(0.0, abs=1e-9)


def test_a_moving_plate_is_met_where_it_is():
    # the plate rising at 0.1 m/s: the impact law's rebound 0.8 * 0.8 + 1.8 * 0.1 = 0.82 m/s
    seen = hop_sightings(0.3, -0.8, 0.82, plate_z=0.002, plate_vz=0.1)
    fit = fit_impact(seen, 0.3 - 0.015, 0.03, 0.8, 1e-6, 0.05)
    assert fit.t == pytest.approx(0.3, abs=2e-4)
    assert fit.plate_z == pytest.approx(0.002, abs=2e-5)
    assert fit.plate_vz == pytest.approx(0.1, abs=1e-9)
    assert fit.v_out == pytest.approx(0.82, abs=3e-3)


def test_the_prior_carries_the_rebound_where_one_sighting_follows():
    # one sighting after the impact and a large height noise: the rebound is the restitution's, not the sighting's
    seen = hop_sightings(0.5, -0.7, 0.6, n_after=1)
    off = [(t, z + (0.01 if t > 0.5 else 0.0), pz, pv) for t, z, pz, pv in seen]
    fit = fit_impact(off, 0.5, 0.03, 0.6 / 0.7, (0.01) ** 2, 0.05)
    assert fit.v_out == pytest.approx(0.6, abs=0.1)  # the sighting alone: 0.6 + 0.01 / 0.004 = 3.1 m/s
    # the sighting alone (4 ms after the impact) would give the rebound to 0.01 / 0.004 = 2.5 m/s;
    # with the prior it is the restitution's 5 % and the approach's own spread, under 0.1 m/s
    assert fit.v_out_var < 0.1 ** 2


def test_the_impact_time_spread_on_noisy_heights_is_near_its_least_squares_bound():
    # 5 mm white noise: the time's spread over many draws within a factor of the closed-form bound
    # from the two slopes, sigma_t ~ sigma / (|v| sqrt(n)) per side
    times = [fit_impact(hop_sightings(0.5, -0.75, 0.7, n_after=6, noise=0.005, seed=s), 0.5, 0.03, 0.7 / 0.75,
                        0.005 ** 2, 0.05).t for s in range(200)]
    spread = float(np.std(times))
    bound = 0.005 / (0.75 * math.sqrt(8 + 6))
    assert spread < 3.0 * bound
    assert abs(float(np.mean(times)) - 0.5) < 2e-3


def test_sightings_that_read_high_meet_over_the_plate_by_their_offset():
    # every height 3 mm high (a size read a little large): the parabolas meet 3 mm up, at the true time
    seen = [(t, z + 0.003, pz, pv) for t, z, pz, pv in hop_sightings(0.5, -0.75, 0.7, n_after=6)]
    fit = fit_impact(seen, 0.51, 0.03, 0.7 / 0.75, 1e-6, 0.05)
    assert fit.offset == pytest.approx(0.003, abs=2e-4)
    assert fit.t == pytest.approx(0.5, abs=3e-4)
    assert fit.v_out == pytest.approx(0.7, abs=5e-3)


def test_no_fit_without_sightings_on_both_sides():
    seen = hop_sightings(0.5, -0.7, 0.6, n_after=0)
    assert fit_impact(seen, 0.5, 0.005, 0.8, 1e-6, 0.05) is None


def test_the_plate_between_sightings_is_linear():
    seen = [(0.0, 0.1, 0.0, 0.0), (0.1, 0.1, 0.01, 0.0)]
    assert plate_at(seen, 0.05) == pytest.approx((0.005, 0.1))
    assert plate_at(seen, 0.2) == pytest.approx((0.01, 0.0))
