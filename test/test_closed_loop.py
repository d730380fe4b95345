"""Experiment 2 offline: the closed loop flies on the estimate and on the truth, stably."""

import math

import numpy as np
import pytest
from tethered_ukf import bag
from tethered_ukf.closed_loop import run_closed_loop, verticality
from tethered_ukf.conversions import estimate_messages
from tethered_ukf.estimator import EstimatorSettings
from tethered_ukf.evaluation import PAPER_TABLE_III, rms_errors
from tethered_ukf.sim.parameters import load_scenario_parameters, load_sim_parameters
from tethered_ukf.sim.scenario import Scenario
from tethered_ukf.tether_control import TetherController, TetherState

# The first 9 s of experiment 2: 5 s of hover (the yaw reference steps to 10 deg at 5 s)
# and the platform's first move, 2 m east in 2 s from 5 s, and 2 s to settle after it.
DURATION_S = 9.0


def scenario(duration_s=DURATION_S, **overrides):
    return Scenario.from_parameters(load_scenario_parameters(
        'experiment2', {'duration_s': duration_s, **overrides}))


def fly(feedback, seed, duration_s=DURATION_S):
    return run_closed_loop(load_sim_parameters(), scenario(duration_s),
                           EstimatorSettings.load(None, {'platform_motion': 'unknown'}),
                           seed=seed, feedback=feedback)


@pytest.fixture(scope='module')
def runs():
    return {(f, seed): fly(f, seed) for f in ('estimate', 'truth') for seed in (1, 2)}


def test_verticality_settle_times_and_bounds():
    t = np.arange(0.0, 20.0, 0.01)
    deg = np.zeros_like(t)
    deg[(t >= 5.0) & (t < 8.0)] = 3.0          # the first move: back under 1 deg at 8 s
    deg[(t >= 8.0) & (t < 12.0)] = 0.5
    deg[t >= 15.0] = 2.0                       # the third move: never back
    length = np.full_like(t, 10.0)
    length[t > 6.0] = 10.4
    v = verticality(t, np.radians(deg), length, 10.0, [5.0, 12.0, 15.0, 30.0])
    # The move at 12 s never went above 1 deg; the one at 30 s is after the data.
    assert v['move_times_s'] == [5.0, 12.0, 15.0]
    assert v['settle_s'][0] == pytest.approx(3.0, abs=1e-9)
    assert v['settle_s'][1:] == [0.0, None]
    assert v['max_inclination_deg'] == pytest.approx(3.0) and 5.0 <= v['max_at_s'] < 5.01
    assert v['rms_inclination_deg'] == pytest.approx(math.sqrt(
        (300 * 9.0 + 400 * 0.25 + 500 * 4.0) / 2000))
    assert v['max_length_error_m'] == pytest.approx(0.4) and v['stable']
    # Unbounded or non-finite: not stable.
    assert not verticality(t, np.radians(deg * 20), length, 10.0, [5.0])['stable']
    deg[100] = np.nan
    assert not verticality(t, np.radians(deg), length, 10.0, [5.0])['stable']


@pytest.mark.slow
def test_the_loop_holds_the_tether_vertical_on_the_estimate_and_on_the_truth(runs):
    for (feedback, seed), r in runs.items():
        v = r.verticality
        hover = r.time_s < 5.0
        quiet = np.degrees(r.inclination_rad[hover][50:])        # after the first 0.5 s
        move = np.degrees(r.inclination_rad[~hover])
        assert v['stable'], (feedback, seed)
        # On truth feedback the hover is exact and the 2 m move inclines the tether by
        # about 3.1 deg (11 deg if the helicopter stayed put); it is back under 1 deg 2.6 s
        # after the move's start. On the estimate, the controller flies the estimate's
        # error: the inclination it sees is off by the attitude error (a tilt error that an
        # accelerometer bias cancels, up to 1.4 deg in these 5 s of hover while the biases
        # are still unobserved), and the move, which the filter does not know of, inclines
        # the tether by about 9 deg.
        final = np.degrees(r.inclination_rad[-1])
        if feedback == 'truth':
            assert quiet.max() < 0.05 and 2.0 < move.max() < 4.0, seed
            assert 2.0 < v['settle_s'][0] < 3.0 and final < 0.2, seed
        else:
            assert 0.5 < quiet.max() < 2.5 and 6.0 < move.max() < 11.0, seed
            assert final < 1.5, seed
        assert v['max_length_error_m'] < 0.3, (feedback, seed)
        # The estimator, flown on or beside, within the paper's Table III (platform unknown).
        rms = rms_errors(r.series, r.truth)
        for key, bound in PAPER_TABLE_III['unknown'].items():
            assert rms[key] < 1.2 * bound, (feedback, seed, key)
        assert r.counts.get('resets', 0) == 0


def test_the_controller_flies_on_estimates_from_the_past_only(runs):
    for seed in (1, 2):
        r = runs[('estimate', seed)]
        # Every 100 Hz controller step after the first estimate used the estimate of the
        # IMU sample 10 ms before it (the tick before), never a later one.
        # (The simulator also asks for its reference once at t = 0: one more call.)
        assert len(r.feedback_age_s) + r.counts['held_steps'] == round(DURATION_S * 100) + 1
        assert r.feedback_age_s == pytest.approx(0.01, abs=1e-9)
        # Before the first estimate (the filter starts at its 50th IMU sample, 0.49 s, at
        # the horizon, 50 ms behind the newest samples), the trim was held.
        assert 50 <= r.counts['held_steps'] <= 70
        assert runs[('truth', seed)].feedback_age_s.size == 0


def test_estimate_and_truth_feedback_fly_different_runs_of_the_same_seed(runs):
    # The same sensors' errors, a different flight: the cost of flying on the estimate.
    e, t = runs[('estimate', 1)], runs[('truth', 1)]
    assert e.verticality['max_inclination_deg'] > 2.0 * t.verticality['max_inclination_deg']
    assert not np.allclose(e.truth.tether, t.truth.tether)


def test_a_run_is_deterministic_per_seed_and_its_estimates_serve_a_client():
    a = run_closed_loop(load_sim_parameters(), scenario(1.0),
                        EstimatorSettings.load(None, {'platform_motion': 'unknown'}), seed=3,
                        keep_estimates=True)
    b = fly('estimate', 3, 1.0)
    assert b.estimates is None and len(a.estimates) == len(a.series)
    # one estimate a tick after the start's 0.49 s window and the 50 ms lag
    assert len(a.series) > 40 and np.array_equal(a.series.state, b.series.state)
    assert np.array_equal(a.truth.tether, b.truth.tether)
    c = fly('estimate', 4, 1.0)
    assert not np.array_equal(a.truth.tether, c.truth.tether)
    # The estimator's topics (tethered_ukf/odom, tethered_ukf/tether) carry all the
    # controller flies on: through the messages it gets the estimate's own state.
    ctrl = TetherController(10.0)
    for e in a.estimates[::25]:
        messages = estimate_messages(e)
        received = TetherState.from_records(bag.record_from_message(messages['odom']),
                                            bag.record_from_message(messages['tether']))
        direct = TetherState.from_estimate(e)
        for field in ('q1_rad', 'q2_rad', 'q3_m', 'quaternion', 'velocity_enu_m_s',
                      'rates_body_rad_s'):
            assert getattr(received, field) == pytest.approx(getattr(direct, field),
                                                             rel=1e-12, abs=1e-12), field
        assert ctrl.controller_input(received).position_m == pytest.approx(
            ctrl.controller_input(direct).position_m, abs=1e-12)
    odom = bag.record_from_message(estimate_messages(a.estimates[0])['odom'])
    tether = bag.record_from_message(estimate_messages(a.estimates[1])['tether'])
    with pytest.raises(ValueError, match='are not one estimate'):
        TetherState.from_records(odom, tether)


def test_scenarios_the_controller_cannot_fly_are_refused():
    settings = EstimatorSettings.load(None, {'platform_motion': 'unknown'})
    one = Scenario.from_parameters(load_scenario_parameters('experiment1', {'duration_s': 1}))
    with pytest.raises(ValueError, match="reference 'hold_position'; the tether controller"):
        run_closed_loop(load_sim_parameters(), one, settings)
    with pytest.raises(ValueError, match='feedback must be one of estimate, truth'):
        run_closed_loop(load_sim_parameters(), scenario(1.0), settings, feedback='both')


def test_replaying_command_stamps_flies_the_same_flight_or_the_delayed_one(runs):
    base = runs[('estimate', 1)]
    epoch_ns = int(round(load_sim_parameters()['epoch_s'] * 1e9))
    steps = np.round(base.time_s * 1e9).astype(np.int64) + epoch_ns
    stamps = [int(round(s * 1e9)) for s in base.series.stamp_s]
    # The offline rule itself (the previous tick's estimate, trim before the first) as a
    # record: the very same flight, bit for bit.
    rule = {int(s): max((e for e in stamps if e < s), default=0) for s in steps}
    same = run_closed_loop(load_sim_parameters(), scenario(), EstimatorSettings.load(
        None, {'platform_motion': 'unknown'}), seed=1, command_stamps_ns=rule)
    np.testing.assert_array_equal(same.inclination_rad, base.inclination_rad)
    assert same.counts['held_steps'] == base.counts['held_steps']
    assert 'schedule_missing' not in same.counts and 'schedule_substituted' not in same.counts
    # Every command 60 ms old and 0.3 s of trim from 6 s (a stalled controller): a
    # different flight, still flown on the estimates of those stamps.
    late = {s: (0 if 6e9 <= s - epoch_ns < 6.3e9 else
                max((e for e in stamps if e <= s - 60_000_000), default=0)) for s in rule}
    delayed = run_closed_loop(load_sim_parameters(), scenario(), EstimatorSettings.load(
        None, {'platform_motion': 'unknown'}), seed=1, command_stamps_ns=late)
    assert delayed.counts['held_steps'] >= base.counts['held_steps'] + 30
    assert np.max(np.abs(delayed.inclination_rad - base.inclination_rad)) > 1e-4
    assert delayed.verticality['stable'] and np.all(delayed.feedback_age_s >= 0.06 - 1e-9)
    with pytest.raises(ValueError, match='command_stamps_ns replays the commands of estimate'):
        run_closed_loop(load_sim_parameters(), scenario(), EstimatorSettings.load(
            None, {'platform_motion': 'unknown'}), seed=1, feedback='truth',
            command_stamps_ns=rule)
