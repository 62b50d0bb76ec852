"""Recording and schedule files: the documented layouts, and clear errors for bad ones."""

import numpy as np
import pytest

import softsnake as ss
from softsnake.tools import Recording, RecordingError, read_recording, read_schedule, write_recording, write_schedule
from softsnake.tools.synthetic import identification_schedule


def _rec(n_frames=6, n_links=3, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / 15.0
    return Recording(t, rng.normal(0, 0.1, (n_frames, 2 * n_links, 2)))


def _lines(rec):
    head = "t," + ",".join(f"x{i}{s},y{i}{s}" for i in range(1, rec.n_links + 1) for s in "ab")
    rows = rec.markers.reshape(len(rec.t), -1)
    return [head] + [",".join([repr(float(t))] + [repr(float(v)) for v in row]) for t, row in zip(rec.t, rows)]


def test_native_layout_round_trips(tmp_path):
    rec = _rec()
    write_recording(tmp_path / "r.csv", rec)
    back = read_recording(tmp_path / "r.csv", n_links=3)
    np.testing.assert_array_equal(back.t, rec.t)
    np.testing.assert_array_equal(back.markers, rec.markers)
    assert back.meta["format"] == "softsnake"


def test_pixels_are_scaled_and_flipped(tmp_path):
    rec = _rec()
    lines = ["# units: px", "# scale: 0.0005"] + _lines(rec)
    (tmp_path / "p.csv").write_text("\n".join(lines))
    back = read_recording(tmp_path / "p.csv")
    np.testing.assert_allclose(back.markers[..., 0], rec.markers[..., 0] * 5e-4)
    np.testing.assert_allclose(back.markers[..., 1], -rec.markers[..., 1] * 5e-4)
    with pytest.raises(ValueError, match="scale"):
        read_recording(tmp_path / "p.csv", scale=-1.0)
    with pytest.raises(ValueError, match="only for units 'px'"):
        read_recording(tmp_path / "p.csv", units="cm", scale=0.1)
    cm = read_recording(tmp_path / "p.csv", units="cm")
    np.testing.assert_allclose(cm.markers, rec.markers * 1e-2)


def test_tracker_multi_export_is_read(tmp_path):
    rec = _rec(n_links=2)
    names = "\t".join(f"mass {c}\t" for c in "ABCD")
    rows = ["\t".join(["t"] + ["x", "y"] * 4)]
    for t, row in zip(rec.t, rec.markers.reshape(len(rec.t), -1)):
        rows.append("\t".join([f"{t:.6f}"] + [f"{100 * v:.6f}" for v in row]) + "\t")
    (tmp_path / "tracker.txt").write_text("\n".join(["#multi:", "\t" + names] + rows) + "\n")
    back = read_recording(tmp_path / "tracker.txt", units="cm")
    assert back.meta["format"] == "tracker"
    np.testing.assert_allclose(back.markers, rec.markers, atol=1e-8)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda ls: ls[:2] + [ls[2] + ",0.5"] + ls[3:], r":3: 14 columns, expected 13"),
        (lambda ls: [ls[0], ls[2], ls[1]] + ls[3:], r":3: frame time .* does not follow"),
        (lambda ls: [ls[0], ls[1], ls[1]] + ls[2:], r"does not follow"),
        (
            lambda ls: [ls[0].replace(",x3a,y3a,x3b,y3b", "")] + [",".join(r.split(",")[:-4]) for r in ls[1:]],
            r"expected n_links = 3",
        ),
        (
            lambda ls: [ls[0].replace(",x3b,y3b", "")] + [",".join(r.split(",")[:-2]) for r in ls[1:]],
            r"the header has 11 columns; expected 1 \+ 4 N",
        ),
        (lambda ls: ls[1:], r"header"),
        (
            lambda ls: [ls[0], ls[1].replace(ls[1].split(",")[3], "abc", 1)] + ls[2:],
            r":2: column 4 \(x1b\): 'abc' is not a number",
        ),
    ],
)
def test_bad_files_name_the_line(tmp_path, edit, match):
    lines = _lines(_rec())
    (tmp_path / "bad.csv").write_text("\n".join(edit(lines)))
    with pytest.raises(RecordingError, match=match):
        read_recording(tmp_path / "bad.csv", n_links=3)


def test_missing_samples_error_drop_or_interpolate(tmp_path):
    rec = _rec(n_frames=10)
    lines = _lines(rec)
    f = lines[4].split(",")  # frame 3
    f[3] = ""  # marker 1 (link 1, b), x
    lines[4] = ",".join(f)
    g = lines[8].split(",")  # frame 7
    g[2] = "nan"  # marker 0, y
    lines[8] = ",".join(g)
    (tmp_path / "m.csv").write_text("\n".join(lines))
    with pytest.raises(RecordingError, match=r":5: marker 1 \(link 1, b\) is missing at t = 0.2 s"):
        read_recording(tmp_path / "m.csv")
    dropped = read_recording(tmp_path / "m.csv", missing="drop")
    assert dropped.dropped == 2 and len(dropped.t) == 8
    assert 3 / 15 not in dropped.t  # the frame is gone, the others keep their times
    np.testing.assert_array_equal(dropped.markers[3], rec.markers[4])
    filled = read_recording(tmp_path / "m.csv", missing="interpolate")
    assert filled.filled == 2 and filled.dropped == 0
    np.testing.assert_allclose(filled.markers[3, 1, 0], 0.5 * (rec.markers[2, 1, 0] + rec.markers[4, 1, 0]))
    with pytest.raises(ValueError, match="missing"):
        read_recording(tmp_path / "m.csv", missing="zero")


def test_schedule_round_trips_and_replays(tmp_path):
    s = identification_schedule(5, duration=8.0)
    write_schedule(tmp_path / "s.csv", s)
    back = read_schedule(tmp_path / "s.csv", n_links=5)
    np.testing.assert_array_equal(back.times, s.times)
    np.testing.assert_array_equal(back.valves, s.valves)
    np.testing.assert_array_equal(back.pressure, s.pressure)
    with pytest.raises(RecordingError, match="a snake of 4 links has 6"):
        read_schedule(tmp_path / "s.csv", n_links=4)
    text = (tmp_path / "s.csv").read_text().splitlines()
    (tmp_path / "b.csv").write_text("\n".join([text[0], text[2], text[1]] + text[3:]))
    with pytest.raises(RecordingError, match=r":3: time 0.0 s does not follow"):
        read_schedule(tmp_path / "b.csv")


def test_valve_schedule_checks_its_input_against_the_model():
    m = ss.SnakeModel.paper_robot()
    bad = ss.ValveSchedule([0.0, 1.0], [[0] * 8, [2] * 8], pressure=3.0)
    with pytest.raises(ValueError, match=r"valves\[1\]\[0\]"):
        ss.rollout(m, bad, 2.0)
    with pytest.raises(ValueError, match="one row per time"):
        ss.ValveSchedule([0.0], [[0] * 8, [0] * 8])
    with pytest.raises(ValueError, match=r"times\[1\]"):
        ss.rollout(m, ss.ValveSchedule([1.0, 0.5], [[0] * 8, [0] * 8]), 2.0)
    with pytest.raises(ValueError, match="pressure"):
        ss.rollout(m, ss.ValveSchedule([0.0], [[1] * 8], pressure=50.0), 2.0)


def _with_row(lines, row, column, value):
    """``lines`` (header first) with data row ``row``'s field ``column`` set to ``value``."""
    out = list(lines)
    fields = out[1 + row].split(",")
    fields[column] = value
    out[1 + row] = ",".join(fields)
    return out


@pytest.mark.parametrize(
    ("row", "column", "value", "match"),
    [
        # the last frame's time: it used to end in an OverflowError from the frame count
        (5, 0, "inf", r"bad.csv:7: the time t = inf is not finite"),
        # the middle frame's: it used to say that the next frame "does not follow inf s"
        (2, 0, "-inf", r"bad.csv:4: the time t = -inf is not finite"),
        # a marker at infinity: it used to be a core error naming no file ("markers[2]")
        (2, 5, "inf", r"bad.csv:4: column 6 \(x2a\) = inf m is out of range \(allowed: a finite position, \|x2a\| <="),
        # finite but absurd: it used to make the pose fit's matrices singular
        (3, 8, "1e308", r"bad.csv:5: column 9 \(y2b\) = 1e\+308 m is out of range"),
        (3, 8, "-1001", r"bad.csv:5: column 9 \(y2b\) = -1001 m is out of range"),
    ],
)
def test_values_a_recording_cannot_hold_are_refused_naming_the_line_and_column(tmp_path, row, column, value, match):
    (tmp_path / "bad.csv").write_text("\n".join(_with_row(_lines(_rec()), row, column, value)))
    with pytest.raises(RecordingError, match=match):
        read_recording(tmp_path / "bad.csv", missing="drop")


def test_the_coordinate_bound_is_in_metres_once_the_units_are_applied(tmp_path):
    from softsnake.tools.recording import MAX_COORDINATE

    assert MAX_COORDINATE == 1e3
    # 900 m in mm is 0.9 m: accepted; 2000 m (in metres) is not
    lines = _with_row(_lines(_rec()), 1, 3, "900000")
    (tmp_path / "mm.csv").write_text("\n".join(["# units: mm"] + lines))
    assert read_recording(tmp_path / "mm.csv").markers[1, 1, 0] == pytest.approx(900.0)
    (tmp_path / "m.csv").write_text("\n".join(_with_row(_lines(_rec()), 1, 3, "2000")))
    with pytest.raises(RecordingError, match=r"m.csv:3: column 4 \(x1b\) = 2000 m"):
        read_recording(tmp_path / "m.csv")
    px = ["# units: px", "# scale: 0.5"] + _with_row(_lines(_rec()), 1, 3, "3000")
    (tmp_path / "px.csv").write_text("\n".join(px))
    with pytest.raises(RecordingError, match=r"px.csv:5: column 4 \(x1b\) = 1500 m .*read from px"):
        read_recording(tmp_path / "px.csv")


def test_a_recording_built_from_arrays_holds_finite_times_and_positions():
    rec = _rec()
    markers = rec.markers.copy()
    markers[3, 2, 1] = np.inf
    with pytest.raises(RecordingError, match=r"frame 3: column 7 \(y2a\) = inf m is out of range"):
        Recording(rec.t, markers)
    markers[3, 2, 1] = np.nan
    with pytest.raises(RecordingError, match=r"frame 3: column 7 \(y2a\) is missing"):
        Recording(rec.t, markers)
    t = rec.t.copy()
    t[2] = np.nan  # used to pass the increasing-time check (NaN compares false)
    with pytest.raises(RecordingError, match=r"frame 2: the time t = nan is not finite"):
        Recording(t, rec.markers)


def test_a_file_that_is_not_utf8_is_refused_naming_its_line(tmp_path):
    data = ("\n".join(_lines(_rec())) + "\n").encode()
    bad = data.replace(b"\n", b"\n\xff", 3).replace(b"\n\xff", b"\n", 2)  # a 0xff at the start of line 4
    (tmp_path / "bin.csv").write_bytes(bad)
    with pytest.raises(RecordingError, match=r"bin.csv:4: not UTF-8 text \(byte 0xff at offset \d+\)"):
        read_recording(tmp_path / "bin.csv")
    (tmp_path / "bin_schedule.csv").write_bytes(b"t,pressure,v0,v1\n\x80\n")
    with pytest.raises(RecordingError, match=r"bin_schedule.csv:2: not UTF-8 text \(byte 0x80"):
        read_schedule(tmp_path / "bin_schedule.csv")


@pytest.mark.parametrize(
    ("comments", "match"),
    [
        (["# units: px", "# scale: abc"], r"c.csv:2: # scale: 'abc' is not a number"),
        (["# units: px", "# scale: -0.5"], r"invalid value for .*c.csv:2: # scale: '-0.5' \(allowed: > 0 metres"),
        (["# note", "# units: furlong"], r"invalid value for .*c.csv:2: # units: 'furlong' \(allowed: m, cm, mm, px\)"),
    ],
)
def test_the_unit_comments_errors_name_their_line(tmp_path, comments, match):
    (tmp_path / "c.csv").write_text("\n".join(comments + _lines(_rec())))
    with pytest.raises(RecordingError, match=match):
        read_recording(tmp_path / "c.csv")
