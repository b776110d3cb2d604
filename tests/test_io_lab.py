"""Lab files: TRC and C3D marker tables, OpenSim Storage files (``bayesik.io`` lab readers).

Three kinds of check: files written here by hand or by an independent writer
(ezc3d) read back exactly; malformed files fail with one line naming the file
and the line; real files of ``tests/data`` (see its README) read as their
own documentation and other readers (OpenSim's) say.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from bayesik.io.c3d import read_c3d
from bayesik.io.errors import BadInput, InputFileError
from bayesik.io.marker_table import LabFileError, MarkerTable, read_marker_table
from bayesik.io.opensim import read_storage, write_storage
from bayesik.io.trc import read_trc

DATA = Path(__file__).parent / "data"
OPENSIM_CORE = DATA / "opensim-core"
WALK_TRC = OPENSIM_CORE / "subject01_walk1.trc"
STATIC_TRC = OPENSIM_CORE / "subject01_static.trc"
WALK_IK_MOT = OPENSIM_CORE / "subject01_walk_IK.mot"
OLD_IK_MOT = OPENSIM_CORE / "subject01_walk1_ik.mot"
WALKING5_C3D = OPENSIM_CORE / "walking5.c3d"
WALKING5_TRC = OPENSIM_CORE / "std_walking5_markers.trc"
TENNIS_C3D = DATA / "kineticstoolkit" / "kinematics_tennis_serve_nan_frames101-400.c3d"

NAN3 = [np.nan] * 3


@pytest.fixture
def opensim():
    """OpenSim's Python package (tests skipped without it), logging to no file in the work tree."""
    module = pytest.importorskip("opensim")
    module.Logger.removeFileSink()
    return module


def _one_line_error(excinfo, path, *words):
    """The error is one line, names the file and says each of ``words``."""
    message = str(excinfo.value)
    assert "\n" not in message, message
    assert str(path) in message, message
    for word in words:
        assert word in message, message


# --- TRC ----------------------------------------------------------------------------------


TRC_KEYS = (
    "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame"
    "\tOrigNumFrames"
)


def _trc_lines(names=("R.ASIS", "R Knee.Lat", "V.Sacral"), units="mm", num_frames=5):
    return [
        "PathFileType\t4\t(X/Y/Z)\thand.trc",
        TRC_KEYS,
        f"100.00\t100.00\t       {num_frames}\t{len(names)}\t{units}\t100.00\t10\t       5",
        "Frame#\tTime\t" + "".join(f"{name}\t\t\t" for name in names),
        "\t\t" + "\t".join(f"X{k}\tY{k}\tZ{k}" for k in range(1, len(names) + 1)) + "\t",
    ]


def _write(path: Path, lines, ending="\n") -> Path:
    path.write_bytes((ending.join(lines) + ending).encode())
    return path


def test_trc_written_as_opensim_shows_reads_back_exactly(tmp_path):
    # CRLF endings, trailing tabs, a name with a space and dots, a blank line
    # before the data, gaps as empty cells, NaN and omitted cells, and a
    # NumFrames (5) that disagrees with the rows (4)
    rows = [
        "10\t0.09\t1234.5\t-987.25\t0.5\t100\t200\t300\t1\t2\t3\t",
        "11\t0.10\t\t\t\t101\tNaN\t301\t1.5\t2.5\t3.5\t",
        "12\t0.11\t1235\t-988\t0.75\t102\t202\t302\t\t\t\t",
        "13\t0.12\t1\t2\t3\t4\t5\t6",
    ]
    path = _write(tmp_path / "hand.trc", [*_trc_lines(), "", *rows], ending="\r\n")
    table = read_trc(path)
    expected_mm = np.array(
        [
            [[1234.5, -987.25, 0.5], [100, 200, 300], [1, 2, 3]],
            [NAN3, NAN3, [1.5, 2.5, 3.5]],  # R Knee.Lat: one NaN makes the marker missing
            [[1235, -988, 0.75], [102, 202, 302], NAN3],
            [[1, 2, 3], [4, 5, 6], NAN3],
        ]
    )
    assert table.labels == ("R.ASIS", "R Knee.Lat", "V.Sacral")
    np.testing.assert_array_equal(table.positions_m, expected_mm * 1e-3)
    np.testing.assert_array_equal(table.time_s, [0.09, 0.10, 0.11, 0.12])
    assert table.rate_hz == 100.0
    assert table.units_in == "mm"
    assert table.first_frame == 10
    assert table.source == str(path)
    assert table.dropped_labels == ()
    assert (table.n_frames, table.n_labels) == (4, 3)
    np.testing.assert_array_equal(table.present, [[1, 1, 1], [0, 0, 1], [1, 1, 0], [1, 1, 0]])


def test_trc_in_metres_and_names_without_columns(tmp_path):
    lines = _trc_lines(names=("A", "B", "Extra"), units="m")
    path = _write(tmp_path / "m.trc", [*lines, "1\t0\t0.5\t0.25\t-1\t1\t2\t3"])
    table = read_trc(path)
    assert table.units_in == "m"
    assert table.labels == ("A", "B")
    assert table.dropped_labels == ("Extra",)
    np.testing.assert_array_equal(table.positions_m, [[[0.5, 0.25, -1], [1, 2, 3]]])


def test_trc_blocks_join_exactly(tmp_path):
    # rows of different widths and gaps on both sides of block boundaries
    rng = np.random.default_rng(15)
    n_frames, names = 23, ("A", "B")
    values_mm = rng.integers(-2_000_000, 2_000_000, (n_frames, 2, 3)) / 1000
    rows = []
    for i in range(n_frames):
        cells = [f"{v:.3f}" for v in values_mm[i].ravel()]
        if i in (9, 10, 19):
            cells[3:6] = ["", "", ""]
        rows.append("\t".join([str(i + 1), f"{i / 100:.2f}", *cells]) + "\t" * (i % 3))
    expected = values_mm.copy()
    expected[[9, 10, 19], 1] = np.nan
    path = _write(tmp_path / "blocks.trc", [*_trc_lines(names=names), *rows])
    table = read_trc(path, block_rows=10)
    np.testing.assert_array_equal(table.positions_m, expected * 1e-3)
    np.testing.assert_array_equal(table.time_s, [float(f"{i / 100:.2f}") for i in range(n_frames)])


def test_trc_of_20000_frames_and_40_markers(tmp_path):
    # a long recording: read by NumPy's parser in blocks, nothing per cell
    rng = np.random.default_rng(2019)
    n_frames, n_markers = 20_000, 40
    values_mm = rng.integers(-2_000_000, 2_000_000, (n_frames, n_markers * 3)) / 1000
    frames = np.column_stack([np.arange(1, n_frames + 1), np.arange(n_frames) / 100])
    names = tuple(f"M{k}" for k in range(n_markers))
    path = tmp_path / "long.trc"
    with open(path, "w") as handle:
        handle.write("\n".join(_trc_lines(names=names)) + "\n")
        np.savetxt(handle, np.column_stack([frames, values_mm]), fmt="%.3f", delimiter="\t")
    table = read_trc(path)
    assert table.n_frames == n_frames and table.labels == names
    np.testing.assert_array_equal(
        table.positions_m, values_mm.reshape(n_frames, n_markers, 3) * 1e-3
    )


BAD_TRC = {
    "units": (_trc_lines(units="cm"), ["1\t0\t1\t2\t3"], ["line 3", "Units 'cm'"]),
    "number": (_trc_lines(), ["1\t0\t1\t2x\t3"], ["line 6", "R.ASIS Y", "'2x'"]),
    "infinite": (_trc_lines(), ["1\t0\t1\tinf\t3"], ["line 6", "infinite"]),
    "short header": (_trc_lines()[:3], [], ["header ends at line 3"]),
    "block without a name": (
        _trc_lines(names=("A",)),
        ["1\t0\t1\t2\t3", "2\t0.01\t1\t2\t3\t\t7"],
        ["line 7", "without a name"],
    ),
    "not a trc": (["Frame#\tTime"], [], ["line 1", "PathFileType"]),
    "no frames": (_trc_lines(), [], ["no frames"]),
    "no time": (_trc_lines(names=("A",)), ["1\t0\t1\t2\t3", "2\t\t1\t2\t3"], ["line 7", "Time"]),
    "repeated name": (_trc_lines(names=("A", "B", "A")), ["1\t0\t1"], ["line 4", "'A'"]),
    "no names": (_trc_lines(names=()), ["1\t0"], ["line 4", "no marker names"]),
}


@pytest.mark.parametrize("case", sorted(BAD_TRC))
def test_bad_trc_fails_in_one_line_naming_file_and_line(tmp_path, case):
    header, rows, words = BAD_TRC[case]
    path = _write(tmp_path / "bad.trc", [*header, *rows])
    with pytest.raises(LabFileError) as excinfo:
        read_trc(path)
    _one_line_error(excinfo, path, *words)


def test_trc_that_cannot_be_opened(tmp_path):
    with pytest.raises(InputFileError):
        read_trc(tmp_path / "missing.trc")
    (tmp_path / "latin1.trc").write_bytes("PathFileType\t4\t(X/Y/Z)\tK\xf6rper\n".encode("latin-1"))
    with pytest.raises(InputFileError, match="not UTF-8"):
        read_trc(tmp_path / "latin1.trc")


def test_real_trc_walk_and_static():
    walk = read_trc(WALK_TRC)
    assert (walk.n_frames, walk.n_labels) == (151, 41)
    assert walk.labels[:3] == ("R.ASIS", "L.ASIS", "V.Sacral") and walk.labels[-1] == "Top.Head"
    assert (walk.rate_hz, walk.units_in, walk.first_frame) == (60.0, "mm", 1)
    assert walk.time_s[0] == 0.0 and walk.time_s[-1] == 2.5
    assert walk.present.all()
    # first and last cells, read here from the text itself
    lines = WALK_TRC.read_text().splitlines()
    first, last = lines[6].split("\t"), lines[-1].split("\t")
    np.testing.assert_array_equal(walk.positions_m[0, 0], [float(c) * 1e-3 for c in first[2:5]])
    np.testing.assert_array_equal(walk.positions_m[-1, -1], [float(c) * 1e-3 for c in last[-4:-1]])

    static = read_trc(STATIC_TRC)
    assert (static.n_frames, static.n_labels) == (300, 49)
    assert set(walk.labels) < set(static.labels)
    assert {"R.Knee.Lat", "R.Knee.Med", "L.Ankle.Lat", "L.Ankle.Med"} <= set(static.labels)


@pytest.mark.parametrize("path", [WALK_TRC, STATIC_TRC, WALKING5_TRC], ids=lambda p: p.name)
def test_trc_as_opensim_reads_it(path, opensim):
    theirs = opensim.TimeSeriesTableVec3(str(path))
    ours = read_trc(path)
    assert ours.labels == tuple(theirs.getColumnLabels())
    np.testing.assert_array_equal(ours.time_s, list(theirs.getIndependentColumn()))
    flat = theirs.flatten()  # kept: a temporary's matrix would be freed under NumPy's feet
    flat_mm = flat.getMatrix().to_numpy().reshape(ours.n_frames, ours.n_labels, 3)
    np.testing.assert_allclose(ours.positions_m, flat_mm * 1e-3, rtol=1e-15, atol=0)


# --- C3D ----------------------------------------------------------------------------------


def _write_c3d(
    path,
    points_mm,
    labels,
    rate=200.0,
    units="mm",
    first_frame=1,
    residuals=None,
    model_outputs=None,
):
    """A C3D file written by ezc3d from points (n_frames, n_points, 3), the independent writer."""
    import ezc3d

    c3d = ezc3d.c3d()
    n_frames, n_points, _ = points_mm.shape
    data = np.ones((4, n_points, n_frames))
    data[:3] = points_mm.transpose(2, 1, 0)
    c3d["parameters"]["POINT"]["RATE"]["value"] = [rate]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = list(labels)
    c3d["parameters"]["POINT"]["UNITS"]["value"] = [units]
    c3d["data"]["points"] = data
    if residuals is not None:
        c3d["data"]["meta_points"]["residuals"] = residuals.T[np.newaxis].astype(float)
    if model_outputs:
        c3d.add_parameter("POINT", "ANGLES", list(model_outputs))
    c3d["header"]["points"]["first_frame"] = first_frame - 1  # ezc3d counts from 0
    c3d.write(str(path))
    return path


def test_c3d_written_by_ezc3d_reads_back_exactly(tmp_path):
    n_frames = 6
    points_mm = (np.arange(n_frames * 4 * 3).reshape(n_frames, 4, 3) + 1) * 0.25  # exact in float32
    residuals = np.zeros((n_frames, 4))
    residuals[2, 1] = -1  # invalid by the standard's mark
    points_mm[3, 2] = 0.0  # all zero: a gap
    points_mm[4, 3, 0] = np.nan  # one coordinate not a number
    labels = ["Subject:RKNE", "Subject:LKNE", "R Toe.Tip", "D"]
    path = _write_c3d(tmp_path / "ez.c3d", points_mm, labels, residuals=residuals, first_frame=10)
    table = read_c3d(path)
    expected_mm = points_mm.copy()
    expected_mm[2, 1] = expected_mm[3, 2] = expected_mm[4, 3] = np.nan
    assert table.labels == tuple(labels)
    np.testing.assert_array_equal(table.positions_m, expected_mm * 1e-3)
    assert (table.rate_hz, table.units_in, table.first_frame) == (200.0, "mm", 10)
    np.testing.assert_array_equal(table.time_s, (9 + np.arange(n_frames)) / 200.0)
    assert table.source == str(path) and table.dropped_labels == ()


def test_c3d_with_more_than_255_labels(tmp_path):
    n_points = 300  # ezc3d writes labels 256 to 300 into POINT:LABELS2
    points_mm = np.arange(2 * n_points * 3, dtype=float).reshape(2, n_points, 3) + 1
    labels = [f"M{k}" for k in range(n_points)]
    table = read_c3d(_write_c3d(tmp_path / "many.c3d", points_mm, labels))
    assert table.labels == tuple(labels)
    np.testing.assert_array_equal(table.positions_m, points_mm * 1e-3)


def test_c3d_first_frame_past_the_headers_16_bits(tmp_path):
    import ezc3d

    points = np.ones((2, 1, 3))
    for start, header_first, expected in [([4464, 1], 1, 70000), ([7, 0], 3, 3)]:
        path = _write_c3d(tmp_path / "t.c3d", points, ["A"], rate=100.0, first_frame=header_first)
        c3d = ezc3d.c3d(str(path))
        c3d.add_parameter("TRIAL", "ACTUAL_START_FIELD", start)
        c3d.write(str(path))
        table = read_c3d(path)
        assert table.first_frame == expected
        np.testing.assert_array_equal(table.time_s, (expected - 1 + np.arange(2)) / 100.0)


def test_c3d_model_outputs_and_units(tmp_path):
    points = np.ones((3, 2, 3))
    path = _write_c3d(
        tmp_path / "m.c3d",
        points,
        ["RKNE", "LKneeAngles"],
        units="m",
        model_outputs=["LKneeAngles"],
    )
    table = read_c3d(path)
    assert table.labels == ("RKNE",) and table.dropped_labels == ("LKneeAngles",)
    assert table.units_in == "m"
    np.testing.assert_array_equal(table.positions_m, np.ones((3, 1, 3)))
    path = _write_c3d(tmp_path / "cm.c3d", points, ["A", "B"], units="cm")
    with pytest.raises(LabFileError) as excinfo:
        read_c3d(path)
    _one_line_error(excinfo, path, "POINT:UNITS", "'cm'")


def test_bad_c3d_fails_in_one_line(tmp_path):
    text = tmp_path / "text.c3d"
    text.write_text("PathFileType\t4\t(X/Y/Z)\n" * 40)
    cut = tmp_path / "cut.c3d"
    cut.write_bytes(WALKING5_C3D.read_bytes()[:20_000])
    empty = tmp_path / "empty.c3d"
    empty.write_bytes(b"")
    for path, words in [
        (text, ["not a C3D file"]),
        (cut, ["cut short", "1103"]),
        (empty, ["not a C3D file"]),
    ]:
        with pytest.raises(LabFileError) as excinfo:
            read_c3d(path)
        _one_line_error(excinfo, path, *words)
    with pytest.raises(InputFileError, match="no such file"):
        read_c3d(tmp_path / "missing.c3d")
    with pytest.raises(InputFileError, match="directory"):
        read_c3d(tmp_path)


def test_real_c3d_with_prefixed_labels_and_gaps():
    table = read_c3d(TENNIS_C3D)
    assert (table.n_frames, table.n_labels) == (300, 39)
    assert all(label.startswith("Derrick:") for label in table.labels)
    assert {"Derrick:LASI", "Derrick:RPSI", "Derrick:RKNE", "Derrick:LHEE"} <= set(table.labels)
    assert (table.rate_hz, table.units_in, table.first_frame) == (50.0, "m", 101)
    np.testing.assert_allclose(table.time_s, (100 + np.arange(300)) / 50, rtol=0, atol=1e-12)
    missing = ~table.present
    shoulder = table.labels.index("Derrick:RSHO")
    assert missing[:, np.arange(39) != shoulder].sum() == 0
    frames = table.first_frame + np.flatnonzero(missing[:, shoulder])
    gaps = [(135, 148), (193, 196), (332, 339), (374, 386)]  # tests/data/README.md
    np.testing.assert_array_equal(frames, np.concatenate([np.arange(a, b + 1) for a, b in gaps]))
    assert np.isnan(table.positions_m[missing]).all()
    assert np.isfinite(table.positions_m[~missing]).all()
    assert 0.1 < np.nanmax(np.abs(table.positions_m)) < 5  # metres, a person on a court


def test_c3d_against_opensims_reading_of_it():
    # std_walking5_markers.trc is OpenSim's reading of walking5.c3d, every 10th
    # frame and the last, written with 5 significant digits: the two agree to
    # half a unit in the 5th digit, 0.5 * 10**(floor(log10|trc|) - 4), plus one
    # rounding of the file's float32 (2**-23 |trc|): 2 of the 7209 values, e.g.
    # 63.39850235 mm written as 63.398, show OpenSim's reader rounded once more
    c3d, trc = read_c3d(WALKING5_C3D), read_trc(WALKING5_TRC)
    assert c3d.labels == trc.labels
    assert (c3d.n_frames, c3d.rate_hz, c3d.units_in) == (1103, 250.0, "mm")
    frames = np.rint(trc.time_s * c3d.rate_hz).astype(int)
    np.testing.assert_array_equal(frames, [*range(0, 1103, 10), 1102])
    np.testing.assert_allclose(c3d.time_s[frames], trc.time_s, rtol=0, atol=1e-12)
    ours, theirs = c3d.positions_m[frames], trc.positions_m
    np.testing.assert_array_equal(np.isnan(ours), np.isnan(theirs))
    seen = ~np.isnan(theirs)
    assert seen.sum() > 3000
    theirs_mm = np.abs(theirs[seen]) * 1e3
    bound_mm = 0.5 * 10.0 ** (np.floor(np.log10(theirs_mm)) - 4) + theirs_mm * 2.0**-23
    assert np.all(np.abs(ours[seen] - theirs[seen]) <= bound_mm * 1e-3)
    assert (~c3d.present).sum() == 20082  # residual -1 in Vicon's file


# --- read_marker_table, MarkerTable ------------------------------------------------------


def test_read_marker_table_by_extension(tmp_path):
    upper = tmp_path / "WALK.TRC"
    shutil.copy(WALK_TRC, upper)
    np.testing.assert_array_equal(
        read_marker_table(upper).positions_m, read_trc(WALK_TRC).positions_m
    )
    assert read_marker_table(TENNIS_C3D).labels == read_c3d(TENNIS_C3D).labels
    for name in ("markers.csv", "markers"):
        with pytest.raises(BadInput) as excinfo:
            read_marker_table(tmp_path / name)
        _one_line_error(excinfo, tmp_path / name, ".trc and .c3d", "read_markers")


def test_marker_table_is_read_only_and_checked():
    table = MarkerTable(("A",), np.zeros((2, 1, 3)), np.array([0.0, 0.1]), 10.0, "m", "x")
    with pytest.raises(ValueError, match="read-only"):
        table.positions_m[0, 0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        table.time_s[0] = 1.0
    with pytest.raises(ValueError, match="labels"):
        MarkerTable(("A", "B"), np.zeros((2, 1, 3)), None, None, "m", "x")
    with pytest.raises(ValueError, match="time_s"):
        MarkerTable(("A",), np.zeros((2, 1, 3)), np.zeros(3), None, "m", "x")


# --- OpenSim Storage ----------------------------------------------------------------------


def _columns(with_nan=True):
    rng = np.random.default_rng(4)
    q = rng.normal(0, 1, (3, 50))
    if with_nan:
        q[1, 7] = np.nan
    q[2, :3] = [1e-300, -1e300, 1 / 3]
    return {
        "time": np.arange(50) / 60,
        "hip_flexion_r": q[0],
        "knee_angle_r": q[1],
        "ankle_angle.r": q[2],
    }


@pytest.mark.parametrize("in_degrees", [True, False])
def test_storage_round_trip_is_exact(tmp_path, in_degrees):
    columns = _columns()
    path = write_storage(tmp_path / "q.mot", columns, "Coordinates", in_degrees)
    header, table = read_storage(path)
    assert header == {
        "name": "Coordinates",
        "version": "1",
        "nRows": "50",
        "nColumns": "4",
        "inDegrees": "yes" if in_degrees else "no",
    }
    assert list(table.columns) == list(columns)
    for label, values in columns.items():
        np.testing.assert_array_equal(table[label].to_numpy(), values)
    assert path.read_text().splitlines()[6] == "time\thip_flexion_r\tknee_angle_r\tankle_angle.r"
    assert "\tnan\t" in path.read_text()


def test_write_storage_refuses_what_the_format_cannot_hold(tmp_path):
    columns = _columns()
    with pytest.raises(ValueError, match="time"):
        write_storage(tmp_path / "a.mot", dict(list(columns.items())[1:]), "q", False)
    with pytest.raises(ValueError, match="shape"):
        write_storage(tmp_path / "b.mot", {**columns, "short": np.zeros(3)}, "q", False)
    for label in ("a\tb", "hip flexion"):  # OpenSim's Storage splits labels on white space
        with pytest.raises(ValueError, match="white space"):
            write_storage(tmp_path / "c.mot", {**columns, label: columns["time"]}, "q", False)
    with pytest.raises(ValueError, match="name"):
        write_storage(tmp_path / "d.mot", columns, "nRows=3", False)
    assert not list(tmp_path.iterdir())


def test_opensim_reads_our_storage(tmp_path, opensim):
    columns = _columns()
    path = write_storage(tmp_path / "q.mot", columns, "Coordinates", True)
    table = opensim.TimeSeriesTable(str(path))
    assert list(table.getColumnLabels()) == list(columns)[1:]
    np.testing.assert_array_equal(list(table.getIndependentColumn()), columns["time"])
    for label in list(columns)[1:]:
        np.testing.assert_array_equal(table.getDependentColumn(label).to_numpy(), columns[label])
    assert table.getTableMetaDataAsString("inDegrees") == "yes"
    # OpenSim's older Storage class stops at the first row holding a NaN
    # (checked with 4.6), so it is given a file without one
    path = write_storage(tmp_path / "full.mot", _columns(with_nan=False), "Coordinates", True)
    storage = opensim.Storage(str(path))
    assert storage.getSize() == 50 and storage.isInDegrees()
    values = opensim.ArrayDouble()
    storage.getDataColumn("ankle_angle.r", values)
    np.testing.assert_array_equal([values.get(i) for i in range(50)], _columns()["ankle_angle.r"])


def test_real_storage_opensim4_and_simm_headers():
    header, table = read_storage(WALK_IK_MOT)
    assert header == {
        "name": "Coordinates",
        "version": "1",
        "nRows": "151",
        "nColumns": "11",
        "inDegrees": "yes",
    }
    assert list(table.columns) == [
        "time",
        "pelvis_tilt",
        "pelvis_tx",
        "pelvis_ty",
        "hip_flexion_r",
        "knee_angle_r",
        "ankle_angle_r",
        "hip_flexion_l",
        "knee_angle_l",
        "ankle_angle_l",
        "lumbar_extension",
    ]
    assert table.shape == (151, 11) and table["time"].iloc[-1] == 2.5
    np.testing.assert_array_equal(table.iloc[0, :3], [0.0, 10.32995988, 0.61213494])

    header, table = read_storage(OLD_IK_MOT)
    assert header == {"name": "first trial", "nRows": "73", "nColumns": "165"}
    assert table.shape == (73, 165)
    assert list(table.columns[:4]) == ["time", "pelvis_tx", "pelvis_ty", "pelvis_tz"]
    assert list(table.columns).count("ground_force_vx") == 2  # one per force plate
    assert (table["time"].iloc[0], table["time"].iloc[-1]) == (0.4, 1.6)
    assert not table.isna().any().any()


BAD_STORAGE = {
    "no endheader": (["Coordinates", "nRows=1", "time\ta", "0\t1"], ["endheader"]),
    "not time first": (["q", "endheader", "a\ttime", "0\t1"], ["line 3", "'time'"]),
    "nColumns": (["q", "nColumns=3", "endheader", "time\ta", "0\t1"], ["line 4", "nColumns=3"]),
    "bad cell": (["q", "endheader", "time\ta", "0\t1", "0.1\tone"], ["line 5", "column 2 (a)"]),
    "short row": (["q", "endheader", "time\ta\tb", "0\t1\t2", "0.1\t1"], ["line 5", "2 cells"]),
    "long row": (["q", "endheader", "time\ta", "0\t1\t2"], ["line 4", "'2'"]),
}


@pytest.mark.parametrize("case", sorted(BAD_STORAGE))
def test_bad_storage_fails_in_one_line(tmp_path, case):
    lines, words = BAD_STORAGE[case]
    path = _write(tmp_path / "bad.sto", lines)
    with pytest.raises(LabFileError) as excinfo:
        read_storage(path)
    _one_line_error(excinfo, path, *words)
