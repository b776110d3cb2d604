"""Reading MODEL.toml and DATA.csv: one test per class of bad input, and what good input gives."""

import pathlib

import numpy as np
import pandas as pd
import pytest

from bayesik import io
from bayesik.kinematics import chain_markers, rotate_about
from bayesik.models import ChainModel, RotationModel, paper_chain

EXAMPLES = pathlib.Path(__file__).parents[1] / "examples"
CHAIN_TOML = EXAMPLES / "chain2.toml"
ROTATION_TOML = EXAMPLES / "rotation.toml"

Q_TRUE = np.array([[0.01, 0.9, -1.4, -0.6], [0.02, 0.89, -1.3, -0.7], [0.0, 0.91, -1.2, -0.8]])


def chain_csv(path, markers_m, names, factor=1.0, time=True) -> pathlib.Path:
    columns = {"time": np.arange(len(markers_m)) / 100.0} if time else {}
    for k, name in enumerate(names):
        columns[f"{name}_x"] = markers_m[:, k, 0] * factor
        columns[f"{name}_y"] = markers_m[:, k, 1] * factor
    pd.DataFrame(columns).to_csv(path, index=False)
    return path


@pytest.fixture
def model():
    return io.read_model(CHAIN_TOML).model


@pytest.fixture
def good_csv(tmp_path, model):
    return chain_csv(tmp_path / "data.csv", chain_markers(Q_TRUE, model), model.marker_names)


def one_line(problem: pytest.ExceptionInfo) -> str:
    message = str(problem.value)
    assert "\n" not in message
    return message


def write(tmp_path, name, text) -> pathlib.Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# ----------------------------------------------------------------------------- good input


def test_example_model_is_the_papers_two_link_chain():
    model_file = io.read_model(CHAIN_TOML)
    model = model_file.model
    paper = paper_chain(2)
    assert isinstance(model, ChainModel) and model_file.source == str(CHAIN_TOML)
    assert model.lengths_m == paper.lengths_m
    for ours, theirs in zip(model.plates_m, paper.plates_m, strict=True):
        np.testing.assert_allclose(ours, theirs, atol=1e-15)
    assert model.marker_names[:2] == ("thigh1", "thigh2")
    assert model.segment_names == ("thigh", "shank")
    assert model_file.priors == {"phi2": ("uniform", np.radians(-170), np.radians(10))}


def test_markers_are_read_in_model_order_and_converted_to_metres(tmp_path, model):
    markers = chain_markers(Q_TRUE, model)
    path = chain_csv(tmp_path / "mm.csv", markers, model.marker_names, factor=1e3)
    # shuffle the columns: the reader maps them by name
    table = pd.read_csv(path)
    table[table.columns[::-1]].to_csv(path, index=False)
    data = io.read_markers(path, model, units="mm")
    np.testing.assert_allclose(data.markers_m, markers, atol=1e-12)
    np.testing.assert_allclose(data.time, [0.0, 0.01, 0.02])


def test_missing_cells_become_nan_for_the_whole_marker(tmp_path, model, good_csv):
    lines = good_csv.read_text().splitlines()
    cells = lines[1].split(",")
    cells[1] = ""  # thigh1_x empty; its y stays
    cells[3], cells[4] = "NaN", "NA"  # thigh2 both
    lines[1] = ",".join(cells)
    data = io.read_markers(write(tmp_path, "gaps.csv", "\n".join(lines) + "\n\n"), model)
    assert data.present[0].tolist() == [False, False] + [True] * 6
    assert np.isnan(data.markers_m[0, :2]).all()
    assert data.present[1:].all()


def test_time_is_optional(tmp_path, model):
    markers = chain_markers(Q_TRUE, model)
    data = io.read_markers(
        chain_csv(tmp_path / "d.csv", markers, model.marker_names, time=False), model
    )
    assert data.time is None and data.n_frames == 3


def test_rotation_model_with_and_without_positions(tmp_path):
    with_positions = io.read_model(ROTATION_TOML).model
    assert isinstance(with_positions, RotationModel) and with_positions.n_markers == 4
    assert with_positions.plate_m.shape == (4, 2)
    assert with_positions.marker_names == ("p1", "p2", "p3", "p4")
    names_only = io.read_model(
        write(tmp_path, "r.toml", 'kind = "rotation"\nmarkers = ["a", "b", "c"]\n')
    ).model
    assert names_only.marker_names == ("a", "b", "c")
    assert names_only.plate_m is None


def test_collinear_markers_still_identify_a_planar_rotation(tmp_path):
    # Two distinct points fix a planar rigid motion, so markers on a line are
    # accepted, and the rotation is recovered exactly from noise-free frames.
    model = io.read_model(
        write(tmp_path, "r.toml", 'kind = "rotation"\nmarkers = ["a", "b", "c"]\n')
    ).model
    line = np.array([[0.1, 0.0], [0.2, 0.0], [0.35, 0.0]])
    cor, dphi = np.array([0.03, -0.02]), np.radians([0.0, 25.0, 40.0])
    frames = rotate_about(line[None], cor[None], dphi)
    path = chain_csv(tmp_path / "line.csv", frames, model.marker_names)
    recording = io.load_recording(tmp_path / "r.toml", path)
    from bayesik import ls

    estimate = ls.estimate("ls", recording.observation(np.array([1, 2])))
    np.testing.assert_allclose(estimate.q, [[*cor, dphi[1]], [*cor, dphi[2]]], atol=1e-9)


# ----------------------------------------------------------------------------- bad input


def test_missing_file_is_an_input_file_error(tmp_path, model):
    with pytest.raises(io.InputFileError) as problem:
        io.read_markers(tmp_path / "nope.csv", model)
    assert "no such file" in one_line(problem)
    with pytest.raises(io.InputFileError):
        io.read_model(tmp_path)


def test_toml_syntax_error_names_the_line(tmp_path):
    path = write(tmp_path, "m.toml", 'kind = "chain"\n\n[[segments]]\nname = thigh\n')
    with pytest.raises(io.ModelFileError) as problem:
        io.read_model(path)
    assert "line 4" in one_line(problem) and "not valid TOML" in str(problem.value)


@pytest.mark.parametrize(
    "edit, line, words",
    [
        (("length = 0.35", "length = -0.35"), 19, "length of segment 2 ('shank')"),
        (("length = 0.35", "lenght = 0.35"), 19, "unknown key 'lenght'"),
        (("shank4 = [0.195, 0.02]", "thigh1 = [0.195, 0.02]"), 24, "'thigh1' is used twice"),
        (("shank2 = [0.295, -0.02]", "shank2 = [0.195, -0.02]"), 22, "coincide"),
        (("shank3 = [0.295, 0.02]", "shank3 = [0.295]"), 23, "position of marker 'shank3'"),
        (('kind = "chain"', 'kind = "chian"'), 5, "key 'kind'"),
        (("[priors]\nphi2", "[priors]\nphi9"), 28, "[priors] names 'phi9'"),
        (('unit = "deg"', 'unit = "mm"'), 28, "unit of the prior of phi2"),
        (("uniform = [-170, 10]", "uniform = [10, -170]"), 28, "low < high"),
    ],
)
def test_model_file_errors_name_the_line_and_key(tmp_path, edit, line, words):
    text = CHAIN_TOML.read_text()
    assert edit[0] in text
    with pytest.raises(io.ModelFileError) as problem:
        io.read_model(write(tmp_path, "m.toml", text.replace(edit[0], edit[1], 1)))
    message = one_line(problem)
    assert f"line {line}:" in message and words in message, message


def test_model_file_missing_key_names_the_table(tmp_path):
    text = CHAIN_TOML.read_text().replace("length = 0.35\n", "", 1)
    with pytest.raises(io.ModelFileError) as problem:
        io.read_model(write(tmp_path, "m.toml", text))
    assert "line 17:" in one_line(problem) and "no key 'length'" in str(problem.value)


def test_empty_file_and_header_without_frames(tmp_path, model, good_csv):
    with pytest.raises(io.EmptyFileError) as problem:
        io.read_markers(write(tmp_path, "empty.csv", "\n  \n"), model)
    assert "empty" in one_line(problem)
    header = good_csv.read_text().splitlines()[0]
    with pytest.raises(io.EmptyFileError) as problem:
        io.read_markers(write(tmp_path, "header.csv", header + "\n"), model)
    assert "no frames" in one_line(problem)


@pytest.mark.parametrize(
    "rename, words",
    [
        (("thigh1_x", "thigh1_z"), "column 2 'thigh1_z' is neither"),
        (("shank4_y,", ""), "no column 'shank4_y' for marker 'shank4'"),
        (("time", "thigh1_x"), "column 'thigh1_x' appears twice"),
    ],
)
def test_wrong_column_names(tmp_path, model, good_csv, rename, words):
    text = good_csv.read_text()
    header, rest = text.split("\n", 1)
    if rename[1] == "":  # drop the column from the header and from every row
        k = header.split(",").index(rename[0].rstrip(","))
        rows = [line.split(",") for line in text.strip().split("\n")]
        text = "\n".join(",".join(r[:k] + r[k + 1 :]) for r in rows) + "\n"
    else:
        text = header.replace(rename[0], rename[1], 1) + "\n" + rest
    with pytest.raises(io.ColumnNameError) as problem:
        io.read_markers(write(tmp_path, "cols.csv", text), model)
    assert words in one_line(problem)


def test_wrong_cell_count_names_the_line(tmp_path, model, good_csv):
    lines = good_csv.read_text().splitlines()
    lines[2] = lines[2].rsplit(",", 1)[0]
    with pytest.raises(io.ColumnCountError) as problem:
        io.read_markers(write(tmp_path, "short.csv", "\n".join(lines)), model)
    assert "line 3: 16 cells, but the header has 17 columns" in one_line(problem)


def test_unknown_marker_is_named_with_a_suggestion(tmp_path, model, good_csv):
    text = good_csv.read_text().replace("shank3_x", "shnak3_x", 1)
    with pytest.raises(io.UnknownMarkerError) as problem:
        io.read_markers(write(tmp_path, "typo.csv", text), model)
    message = one_line(problem)
    assert "marker 'shnak3'" in message and "did you mean 'shank3'?" in message


def test_non_numeric_cell_names_line_and_column(tmp_path, model, good_csv):
    lines = good_csv.read_text().splitlines()
    cells = lines[3].split(",")
    cells[6] = "12,5".replace(",", ";")
    lines[3] = ",".join(cells)
    with pytest.raises(io.NonNumericError) as problem:
        io.read_markers(write(tmp_path, "text.csv", "\n".join(lines)), model)
    assert "line 4, column 'thigh3_y': '12;5' is not a number" in one_line(problem)


@pytest.mark.parametrize("cell", ["inf", "-Infinity", "1e400"])
def test_infinite_cell_is_refused(tmp_path, model, good_csv, cell):
    lines = good_csv.read_text().splitlines()
    cells = lines[1].split(",")
    cells[2] = cell
    lines[1] = ",".join(cells)
    with pytest.raises(io.InfiniteValueError) as problem:
        io.read_markers(write(tmp_path, "inf.csv", "\n".join(lines)), model)
    assert f"line 2, column 'thigh1_y': '{cell}' is infinite" in one_line(problem)


def test_millimetres_read_as_metres_suggest_units_mm(tmp_path, model):
    markers = chain_markers(Q_TRUE, model)
    path = chain_csv(tmp_path / "mm.csv", markers, model.marker_names, factor=1e3)
    with pytest.raises(io.UnitsError) as problem:
        io.load_recording(CHAIN_TOML, path, units="m")
    message = one_line(problem)
    assert "1000 times as far apart" in message and "look like millimetres" in message
    assert "--units" not in message  # a library message: the command line adds its flag
    assert (problem.value.argument, problem.value.suggestion) == ("units", "mm")
    assert io.load_recording(CHAIN_TOML, path, units="mm").spacing_ratio == pytest.approx(1)


def test_metres_read_as_millimetres_suggest_units_m(tmp_path, model, good_csv):
    with pytest.raises(io.UnitsError) as problem:
        io.load_recording(CHAIN_TOML, good_csv, units="mm")
    assert "look like metres" in one_line(problem)
    assert (problem.value.argument, problem.value.suggestion) == ("units", "m")


def test_coincident_markers_make_a_rotation_unidentifiable(tmp_path):
    model_path = write(tmp_path, "r.toml", 'kind = "rotation"\nmarkers = ["a", "b", "c"]\n')
    point = np.array([0.2, 0.1])
    frames = np.stack([np.tile(point, (3, 1)), np.tile(point + 0.01, (3, 1))])
    path = chain_csv(tmp_path / "same.csv", frames, ("a", "b", "c"))
    with pytest.raises(io.UnidentifiableRotationError) as problem:
        io.load_recording(model_path, path)
    assert "coincident markers" in one_line(problem)
    # ... and in the model file, when positions are given
    text = ROTATION_TOML.read_text().replace("p2 = [0.365, -0.02]", "p2 = [0.265, -0.02]")
    with pytest.raises(io.ModelFileError) as problem:
        io.read_model(write(tmp_path, "r2.toml", text))
    assert "line 10:" in one_line(problem) and "coincide" in str(problem.value)


def test_reference_frame_must_exist(tmp_path):
    data = EXAMPLES / "rotation_markers.csv"
    with pytest.raises(io.ReferenceFrameError) as problem:
        io.load_recording(ROTATION_TOML, data, reference_frame=41)
    assert "frames are numbered 0 to 40" in one_line(problem)
    with pytest.raises(io.BadInput) as problem:
        io.load_recording(CHAIN_TOML, EXAMPLES / "chain2_markers.csv", "mm", reference_frame=1)
    assert "a reference frame applies to rotations" in one_line(problem)


ERROR_CLASSES = [
    c
    for c in vars(io).values()
    if isinstance(c, type) and issubclass(c, io.BadInput) and c is not io.BadInput
]


@pytest.mark.parametrize("error", ERROR_CLASSES, ids=lambda c: c.__name__)
def test_every_bad_input_exits_2_with_one_line_and_its_flag(error, tmp_path, capsys, monkeypatch):
    # whatever kind of bad input reading the recording meets, the command line
    # reports it the same way: one line, the flag that fixes it, exit 2
    from bayesik.cli import main

    def fails(*args, **kwargs):
        raise error("a problem\nwith a second line", argument="units", suggestion="mm")

    monkeypatch.setattr(io, "load_recording", fails)
    code = main(["fit", "--model", "m.toml", "--markers", "d.csv", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert issubclass(error, ValueError)
    assert code == 2 and err == "bayesik fit: a problem; pass --units mm\n"
    assert not (tmp_path / "o").exists()


# ----------------------------------------------------------------------------- lab files


def chain_toml(tmp_path, extra: str = "", name: str = "m.toml") -> pathlib.Path:
    """The example chain with more top-level keys (before its tables)."""
    text = CHAIN_TOML.read_text().replace('name = "paper 2-link chain"', f'name = "x"\n{extra}', 1)
    return write(tmp_path, name, text)


@pytest.mark.parametrize(
    "plane, axes, signs, normal",
    [
        ('["X", "Y"]', (0, 1), (1, 1), 2),
        ('["Z", "-Y"]', (2, 1), (1, -1), 0),
        ('["-x", "z"]', (0, 2), (-1, 1), 1),
    ],
)
def test_the_plane_names_two_lab_axes(tmp_path, plane, axes, signs, normal):
    model_file = io.read_model(chain_toml(tmp_path, f"plane = {plane}"))
    assert model_file.plane.axes == axes and model_file.plane.signs == signs
    assert model_file.plane.normal == normal
    lab = np.array([[1.0, 2.0, 3.0]])
    expected = [signs[0] * lab[0, axes[0]], signs[1] * lab[0, axes[1]]]
    np.testing.assert_array_equal(model_file.plane.project(lab)[0], expected)


@pytest.mark.parametrize(
    "plane, words",
    [
        ('["X", "X"]', "the same axis twice"),
        ('["X", "W"]', "is not X, Y or Z"),
        ('"XY"', "two lab axes"),
    ],
)
def test_a_bad_plane_is_refused_with_its_line(tmp_path, plane, words):
    with pytest.raises(io.ModelFileError) as problem:
        io.read_model(chain_toml(tmp_path, f"plane = {plane}"))
    assert "line 7:" in one_line(problem) and words in str(problem.value)


def test_named_coordinates_read_a_parameter_with_a_sign_and_a_zero(tmp_path):
    text = CHAIN_TOML.read_text() + (
        '\n[coordinates]\nknee_flexion = "-phi2"\n'
        'hip_flexion = { parameter = "phi1", zero = -90.0 }\n'
        'hip_x = { parameter = "rx", zero = 10, unit = "mm" }\n'
    )
    model_file = io.read_model(write(tmp_path, "c.toml", text))
    knee, hip, hip_x = model_file.coordinates
    assert (knee.name, knee.parameter, knee.sign, knee.zero, knee.column) == (
        "knee_flexion", "phi2", -1, 0.0, "knee_flexion_deg"
    )  # fmt: skip
    np.testing.assert_allclose(knee.of(np.radians([-30.0, 5.0])), [30.0, -5.0])
    np.testing.assert_allclose(hip.of(np.radians(-60.0)), 30.0)
    assert hip_x.column == "hip_x_m" and hip_x.of(0.03) == pytest.approx(0.02)


@pytest.mark.parametrize(
    "entry, words",
    [
        ('k = "phi7"', "reads parameter 'phi7'"),
        ('k = { parameter = "phi2", sign = 2 }', "must be 1 or -1"),
        ('k = { parameter = "phi2", unit = "mm" }', "must be rad or deg"),
        ('phi2 = "phi2"', "is used twice (or is a parameter's)"),
    ],
)
def test_bad_coordinates_are_refused(tmp_path, entry, words):
    text = CHAIN_TOML.read_text() + f"\n[coordinates]\n{entry}\n"
    with pytest.raises(io.ModelFileError) as problem:
        io.read_model(write(tmp_path, "c.toml", text))
    assert words in one_line(problem)


def test_marker_names_with_dots_need_no_quotes_and_colons_say_to_quote(tmp_path):
    text = CHAIN_TOML.read_text().replace("thigh1 = ", "R.Thigh.Upper = ", 1)
    model = io.read_model(write(tmp_path, "dots.toml", text)).model
    assert model.marker_names[0] == "R.Thigh.Upper"
    text = CHAIN_TOML.read_text().replace("thigh1 = ", "Subject:RTHI = ", 1)
    with pytest.raises(io.ModelFileError) as problem:
        io.read_model(write(tmp_path, "colon.toml", text))
    assert "must be quoted" in one_line(problem) and '"Subject:RTHI" = ' in str(problem.value)
    text = CHAIN_TOML.read_text().replace("thigh1 = ", '"Subject:RTHI" = ', 1)
    assert io.read_model(write(tmp_path, "quoted.toml", text)).model.marker_names[0] == (
        "Subject:RTHI"
    )


@pytest.mark.parametrize(
    "edit, words",
    [
        (("length = 0.45", "length = 450"), "is the length in millimetres"),
        (("thigh1 = [0.265, -0.02]", "thigh1 = [265.0, -20.0]"), "in millimetres"),
    ],
)
def test_a_length_in_other_units_than_its_markers_is_refused(tmp_path, edit, words):
    # a length in mm among positions in m: every frame came back ls-local-minimum
    # with sigma-hat 195 m before this check
    text = CHAIN_TOML.read_text().replace(edit[0], edit[1], 1)
    with pytest.raises(io.ModelFileError) as problem:
        io.read_model(write(tmp_path, "mm.toml", text))
    assert words in one_line(problem)


def test_a_3d_marker_file_needs_the_models_plane(tmp_path):
    with pytest.raises(io.ModelFileError) as problem:
        io.load_recording(CHAIN_TOML, tmp_path / "walk.trc")
    assert "plane = [" in one_line(problem) and "3D" in str(problem.value)


def test_labels_map_to_model_markers_with_or_without_a_prefix():
    from bayesik.io.mapping import match_labels

    labels = ["Sub:RASI", "Sub:RKNE", "Sub:RANK", "LASI", "Sub:RTOE"]
    index, ignored = match_labels(["RKNE", "LASI", "Sub:RASI"], labels, "f.c3d")
    assert index.tolist() == [1, 3, 0] and ignored == ("Sub:RANK", "Sub:RTOE")
    with pytest.raises(io.UnknownMarkerError) as problem:
        match_labels(["RKNEE"], labels, "f.c3d")
    assert "nearest labels: 'Sub:RKNE'" in one_line(problem)
    with pytest.raises(io.UnknownMarkerError) as problem:
        match_labels(["rkne"], labels, "f.c3d")
    assert "'Sub:RKNE' differs only in case" in one_line(problem)
    with pytest.raises(io.ColumnNameError, match="could be any of"):
        match_labels(["RKNE"], ["A:RKNE", "B:RKNE"], "f.c3d")
    with pytest.raises(io.ColumnNameError, match="appears twice"):
        match_labels(["RKNE"], ["RKNE", "RKNE"], "f.c3d")


def test_two_studies_may_make_the_same_parent_folder_at_once(tmp_path, monkeypatch):
    # reproduce prepares each study's folder in its own worker: both see
    # studies/ missing and both make it; the second must not fail (it did:
    # "cannot write to output folder ...: File exists")
    from bayesik.io import output

    parent = tmp_path / "studies"
    real_mkdir = pathlib.Path.mkdir

    def mkdir_after_a_neighbour(self, *args, **kwargs):
        if self == parent:
            real_mkdir(self)  # the other worker got there first
        return real_mkdir(self, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, "mkdir", mkdir_after_a_neighbour)
    made = output.prepare_output_folder(parent / "chain2")
    assert made.is_dir() and parent.is_dir()
