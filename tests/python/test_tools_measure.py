"""Measurements on recordings (Algorithms 1-2, CoM velocity, shape RMS) and the batch of models."""

import math

import numpy as np
import pytest

import softsnake as ss
from softsnake.tools import measure as me
from softsnake.tools.synthetic import identification_schedule, synthesize


def _markers(model, kappa, psi=0.3, p=(0.1, -0.2), offset=None):
    """Exact markers of a body with curvatures kappa (through the core's own kinematics)."""
    n = model.n_links
    traj = ss.rollout(model, ss.Serpentine(amplitude=0.0, bias=list(kappa)), 0.01, dt=0.01, record_dt=0.01)
    theta, links = traj.theta[:1], traj.links[:1]
    c, s = math.cos(psi), math.sin(psi)
    rot = np.array([[c, -s], [s, c]])
    links = (links - traj.com[0]) @ rot.T + np.array(p)
    return me.markers_of(model, theta + psi, links, offset or model.l1), n


def test_algorithm1_recovers_known_curvatures():
    m = ss.SnakeModel.paper_robot()
    kappa = [12.0, -7.5, 0.0, 30.0]
    markers, _ = _markers(m, kappa)
    np.testing.assert_allclose(me.curvatures(markers, m.l2)[0], kappa, atol=1e-9)
    # one frame, and a body turned through +-pi: atan2 keeps the quadrant
    markers2, _ = _markers(m, kappa, psi=math.pi - 0.05)
    np.testing.assert_allclose(ss.segment_curvatures(markers2[0], m.l2), kappa, atol=1e-9)
    with pytest.raises(ValueError, match="markers must have shape"):
        ss.segment_curvatures(np.zeros((3, 10, 3)), m.l2)
    bad = markers.copy()
    bad[0, 3, 1] = np.nan
    with pytest.raises(ValueError, match=r"markers\[0\].*marker 3"):
        ss.segment_curvatures(bad, m.l2)


def test_pose_fit_is_exact_on_clean_markers_and_beats_the_marker_pairs_on_noisy_ones():
    m = ss.SnakeModel.paper_robot()
    sched = identification_schedule(5, duration=6.0)
    traj = ss.rollout(m.replace(segment_offset=[1.0, -0.5, 0.2, 0.4]), sched, 6.0, dt=2e-3, record_dt=1 / 15)
    clean = me.markers_of(m, traj.theta, traj.links, m.l1)
    theta, centres = me.fit_poses(m, clean, m.l1)
    np.testing.assert_allclose(theta, traj.theta, atol=1e-9)
    np.testing.assert_allclose(centres, traj.links, atol=1e-9)
    noisy = clean + np.random.default_rng(3).normal(0, 1e-3, clean.shape)
    pair_theta, _ = me.link_frames(noisy)
    fit_theta, _ = me.fit_poses(m, noisy, m.l1)
    err_pairs = np.std(pair_theta.mean(1) - traj.theta.mean(1))
    err_fit = np.std(fit_theta.mean(1) - traj.theta.mean(1))
    assert err_fit < 0.4 * err_pairs, (err_fit, err_pairs)


def test_moving_line_fit_is_exact_for_uniform_motion_and_uses_each_frames_time():
    t = np.delete(np.arange(40) / 15.0, [7, 8, 20])  # dropped frames
    com = np.stack([0.05 * t + 0.1, -0.02 * t], axis=1)
    v = me.com_velocity(t, com)
    np.testing.assert_allclose(v, np.tile([0.05, -0.02], (len(t), 1)), atol=1e-12)


def test_shape_rms_is_zero_for_the_same_body_and_ignores_pose():
    m = ss.SnakeModel.paper_robot()
    sched = identification_schedule(5, duration=5.0)
    traj = ss.rollout(m, sched, 5.0, dt=2e-3, record_dt=1 / 15)
    a = me.measure_trajectory(traj)
    # the same shapes moved and turned: the CoM frame with zero mean heading removes it
    b = me.measure_trajectory(traj)
    c, s = math.cos(1.1), math.sin(1.1)
    rot = np.array([[c, -s], [s, c]])
    b.centres = b.centres @ rot.T + np.array([0.3, 0.7])
    b.com = b.centres.mean(axis=1)
    b.theta = b.theta + 1.1
    b.heading = b.heading + 1.1
    assert me.shape_rms(m, a, b).max() < 1e-12
    # a different gait phase is a different shape
    b2 = me.measure_trajectory(traj, traj.t[::-1].copy())
    assert me.shape_rms(m, a, b2).mean() > 5e-3


def test_measurements_of_a_synthetic_recording_match_the_simulation():
    truth = ss.SnakeModel.paper_robot().replace(segment_offset=[0.9, -0.4, 0.5, 0.7])
    sched = identification_schedule(5, duration=12.0)
    rec = synthesize(truth, sched, duration=12.0, seed=5)
    mr = me.measure_recording(rec, truth)
    ms = me.measure_trajectory(ss.rollout(truth, sched, 12.0, dt=1e-3, record_dt=1 / 15), rec.t)
    res = me.compare(truth, mr, ms)
    # Algorithm 1 on 1 mm marker noise over 16 mm marker pairs: about 3 1/m
    assert 2.0 < res["curvature_rms"] < 4.0
    assert res["com_error_max"] < 3e-3
    assert res["shape_rms_frac"] < 0.005
    assert abs(mr.distance() - ms.distance()) < 0.01 * ms.distance()
    np.testing.assert_allclose(mr.tail_angle, mr.theta[:, -1])


def test_rollout_models_equals_one_at_a_time_and_reports_failures():
    base = ss.SnakeModel.paper_robot()
    models = [base.replace(mu_n=0.5 + 0.05 * i, tau1=0.1 + 0.01 * i) for i in range(4)]
    sched = identification_schedule(5, duration=4.0)
    batch = ss.rollout_models(models, sched, 4.0, dt=5e-3, record_dt=0.1, num_threads=2)
    for m, tr in zip(models, batch):
        one = ss.rollout(m, sched, 4.0, dt=5e-3, record_dt=0.1)
        np.testing.assert_array_equal(one.com, tr.com)
        np.testing.assert_array_equal(one.kappa, tr.kappa)
    assert not np.array_equal(batch[0].com, batch[1].com)
    with pytest.raises(ValueError, match=r"models\[1\].n_links"):
        ss.rollout_models([base, base.replace(n_links=4)], ss.SquareWaveValves(), 1.0)
    with pytest.raises(TypeError, match=r"models\[0\] must be a SnakeModel"):
        ss.rollout_models([1.0], ss.SquareWaveValves(), 1.0)
    with pytest.raises(ValueError, match="errors"):
        ss.rollout_models([base], ss.SquareWaveValves(), 1.0, errors="ignore")
    assert ss.rollout_models([], ss.SquareWaveValves(), 1.0) == []


@pytest.fixture(scope="module")
def short_recording():
    """3 s of the non-uniform snake at 15 fps with 1 mm marker noise."""
    from softsnake.tools.synthetic import example_truth

    truth = example_truth()
    sched = identification_schedule(5, duration=3.0, blocks=((1.0, 0.6, 4.0),))
    return truth, synthesize(truth, sched, duration=3.0, seed=3)


def _relabelled(rec, factor=1.0, time_factor=1.0, units="m"):
    """``rec`` with its positions multiplied by ``factor`` (its times by
    ``time_factor``), as a reader would return a file in other units read as ``units``."""
    return me.Recording(rec.t * time_factor, rec.markers * factor, source="rec.csv", meta={"units": units})


def test_the_markers_of_a_recording_span_the_models_body(short_recording):
    # the straight body's polyline through the markers is the body length (markers at +-l1);
    # the bent one's is shorter by the chords' sag, and the noise (1 mm) adds a little
    truth, rec = short_recording
    assert me.marker_span(truth, truth.l1) == pytest.approx(truth.body_length, rel=1e-12)
    spans = me.check_scale(rec, truth, truth.l1)
    np.testing.assert_allclose(spans / truth.body_length, 1.0, atol=0.03)
    # markers halfway to the centres: the links' parts shrink, the gaps between them grow
    d = 0.5 * truth.l1
    assert me.marker_span(truth, d) == pytest.approx(2 * 5 * d + 4 * (truth.l2 + truth.l1), rel=1e-12)


@pytest.mark.parametrize(
    ("factor", "units", "looks_like"),
    [(1e3, "m", "mm"), (1e2, "m", "cm"), (1e-3, "mm", "m"), (10.0, "cm", "mm"), (20.0, "m", None), (0.1, "px", None)],
)
def test_a_recording_in_other_units_than_its_label_is_refused_with_its_span(short_recording, factor, units, looks_like):
    # mm data read as m used to be measured as a 240 m snake (rc 0); the positions here are
    # those the reader returns (in metres), the label says what the file said
    truth, rec = short_recording
    bad = _relabelled(rec, factor, units=units)
    span = f"{float(np.median(me.check_scale(rec, truth, truth.l1))) * factor:.4g}"
    hint = f"the data looks like {looks_like}, not {units}" if looks_like else f"the data is not in {units}"
    if units == "px":
        hint = r"check the scale \(metres per pixel, --scale\)"
    match = rf"rec.csv: the markers span {span} m head to tail .*allowed: 0.5 to 2 .*{hint}"
    with pytest.raises(ValueError, match=match):
        me.measure_recording(bad, truth)


def test_markers_all_at_the_origin_are_refused(short_recording):
    # they used to give a CoM error of 1.8e33 % of the distance travelled
    truth, rec = short_recording
    with pytest.raises(ValueError, match="the markers span 0 m head to tail .*sit at one point"):
        me.measure_recording(_relabelled(rec, 0.0), truth)


def test_a_mistracked_frame_is_refused_naming_it(short_recording):
    truth, rec = short_recording
    markers = rec.markers.copy()
    markers[7, 4] += [0.3, 0.0]  # one marker 30 cm off: the span grows by 0.6 m = 2.5 bodies
    bad = me.Recording(rec.t, markers, source="rec.csv")
    with pytest.raises(ValueError, match=rf"rec.csv: frame 7 \(t = {rec.t[7]:.6g} s\) and 0 more: the markers span"):
        me.measure_recording(bad, truth)


def test_a_recording_faster_than_the_snake_crawls_is_warned_of(short_recording, recwarn):
    truth, rec = short_recording
    me.measure_recording(rec, truth)
    assert not [w for w in recwarn if "CoM speed" in str(w.message)]
    fast = _relabelled(rec, time_factor=1e-3)  # times in ms read as s: 1000 times faster
    speed = float(me.measure_recording(rec, truth).speed.mean()) * 1e3
    match = rf"rec.csv: the mean CoM speed is {speed:.4g} m/s = .* body lengths per second"
    with pytest.warns(UserWarning, match=match):
        me.measure_recording(fast, truth)
