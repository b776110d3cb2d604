"""A 3D tree as an OpenSim model, and OpenSim's IK of it (needs ``pip install opensim``).

:func:`opensim_model` builds an ``opensim.Model`` of a
:class:`~bayesik.kinematics.tree.TreeModel`: one body per segment (1 kg, a
nominal inertia: IK does not read them), one ``CustomJoint`` per joint, whose
``SpatialTransform`` turns about the joint's axes in order (body-fixed, as
bayesik's) and translates along its translation axes in the parent's offset
frame; the joint frame's offset in the parent as the joint's
``location_in_parent`` and ``orientation_in_parent`` (body-fixed XYZ angles);
each coordinate under bayesik's name; the markers on their bodies. Its
markers equal :func:`~bayesik.kinematics.tree.tree_markers` to rounding
(``tests/test_tree.py``). :func:`write_osim` writes it as a ``.osim`` file.

:func:`opensim_ik` runs ``opensim.InverseKinematicsSolver`` (its marker tasks,
every weight 1, no coordinate tasks) frame by frame at a solver accuracy, as
OpenSim's IK tool does, warm-started from the previous frame.
"""

from __future__ import annotations

import pathlib
import tempfile

import numpy as np

from bayesik.kinematics import so3
from bayesik.kinematics.tree import TreeModel

OPENSIM_ACCURACY = 1e-5
"""OpenSim's IK tool's default accuracy."""


def _axis(letter: str):
    import opensim

    return opensim.Vec3(*np.eye(3)["XYZ".index(letter)])


def opensim_model(tree: TreeModel):
    """The ``opensim.Model`` of ``tree`` (see the module doc), systems not yet built."""
    import opensim

    model = opensim.Model()
    model.setName(tree.name)
    bodies = {}
    for s in tree.segments:
        body = opensim.Body(s.name, 1.0, opensim.Vec3(0), opensim.Inertia(0.01, 0.01, 0.01))
        model.addBody(body)
        bodies[s.name] = body
        transform = opensim.SpatialTransform()
        n_t = len(s.translations)
        spare = [a for a in "XYZ" if a not in s.rotations]
        for k in range(3):  # rotations: the joint's, then fixed ones about the axes left
            axis = transform.updTransformAxis(k)
            if k < len(s.rotations):
                axis.setCoordinateNames(opensim.ArrayStr(s.coordinates[n_t + k], 1))
                axis.setAxis(_axis(s.rotations[k]))
                axis.set_function(opensim.LinearFunction())
            else:
                axis.setAxis(_axis(spare[k - len(s.rotations)]))
                axis.set_function(opensim.Constant(0.0))
        for k in range(3):
            axis = transform.updTransformAxis(3 + k)
            if k < n_t:
                axis.setCoordinateNames(opensim.ArrayStr(s.coordinates[k], 1))
                axis.setAxis(_axis(s.translations[k]))
                axis.set_function(opensim.LinearFunction())
            else:
                axis.setAxis(_axis("XYZ"[k]))
                axis.set_function(opensim.Constant(0.0))
        parent = model.getGround() if s.parent is None else bodies[s.parent]
        orientation = so3.euler_from_matrix(np.array(s.offset_rotation), "XYZ")
        joint = opensim.CustomJoint(
            f"{s.name}_joint",
            parent,
            opensim.Vec3(*s.offset_m),
            opensim.Vec3(*orientation),
            body,
            opensim.Vec3(0),
            opensim.Vec3(0),
            transform,
        )
        model.addJoint(joint)
        for name, position in s.markers:
            model.addMarker(opensim.Marker(name, body, opensim.Vec3(*position)))
    return model


def write_osim(tree: TreeModel, path) -> pathlib.Path:
    """Write ``tree`` as an OpenSim ``.osim`` file; returns its path."""
    model = opensim_model(tree)
    model.finalizeConnections()
    model.printToXML(str(path))
    return pathlib.Path(path)


def opensim_markers(tree: TreeModel, q) -> np.ndarray:
    """OpenSim's marker positions of ``tree`` at poses ``q`` (n, n_q), (n, M, 3)."""
    model = opensim_model(tree)
    state = model.initSystem()
    coordinates = model.getCoordinateSet()
    markers = model.getMarkerSet()
    out = np.zeros((len(q), tree.n_markers, 3))
    for i, row in enumerate(np.atleast_2d(q)):
        for name, value in zip(tree.param_names, row, strict=True):
            coordinates.get(name).setValue(state, float(value), False)
        model.realizePosition(state)
        for k, name in enumerate(tree.marker_names):
            location = markers.get(name).getLocationInGround(state)
            out[i, k] = [location.get(j) for j in range(3)]
    return out


def opensim_ik(tree: TreeModel, markers_m, rate_hz: float = 100.0, accuracy=OPENSIM_ACCURACY):
    """OpenSim's IK of ``markers_m`` (n, M, 3) (m, NaN missing): the coordinates
    (n, n_q) in bayesik's order."""
    import opensim

    from bayesik.io.trc import write_trc

    model = opensim_model(tree)
    model.initSystem()
    weights = opensim.SetMarkerWeights()
    for name in tree.marker_names:
        weights.cloneAndAppend(opensim.MarkerWeight(name, 1.0))
    with tempfile.TemporaryDirectory() as folder:
        path = write_trc(pathlib.Path(folder) / "markers.trc", tree.marker_names, markers_m,
                         rate_hz, units="m")  # fmt: skip
        reference = opensim.MarkersReference(str(path), weights)
    solver = opensim.InverseKinematicsSolver(
        model, reference, opensim.SimTKArrayCoordinateReference(), np.inf
    )
    solver.setAccuracy(accuracy)
    state = model.initSystem()
    coordinates = model.getCoordinateSet()
    times = np.arange(len(markers_m)) / rate_hz
    q = np.zeros((len(markers_m), tree.n_params))
    state.setTime(times[0])
    solver.assemble(state)
    for i, t in enumerate(times):
        state.setTime(t)
        solver.track(state)
        q[i] = [coordinates.get(name).getValue(state) for name in tree.param_names]
    return q
