"""The posterior file, ``posterior.nc``: ArviZ InferenceData written chunk by chunk.

A chain's file also holds a ``posterior_predictive`` group
(:func:`chain_predictive`): every model marker's predicted reading at every
draw, ``<marker>_x`` and ``<marker>_y`` with dims ``chain, draw, frame``.
"""

from __future__ import annotations

import pathlib
import warnings

import numpy as np

PREDICTIVE_BLOCK_FRAMES = 64
"""Frames whose predictive markers are made and written at once (memory holds
one block of them: 64 frames x 4000 draws x 12 markers x 2 axes, 50 MB in
float64 and its float32 copy, about 75 MB with the intermediates)."""


def chain_predictive(model, q, sigma_m, frames, seed: int):
    """The posterior predictive of a chain's markers, as an ``xarray.Dataset``.

    Parameters
    ----------
    model : ChainModel
    q : ndarray, shape (chains, draws, frames, p) or (..., p + 2 n)
        Pose draws, each followed by every segment's cluster offset (x, y) where
        the model moves clusters (``residual="cluster"``; ``n`` segments).
    sigma_m : float or ndarray, broadcastable to (chains, draws, frames)
        The marker noise sd of each draw (a trajectory's fitted value, or one
        per frame (frames,) where it varies over time).
    frames : ndarray of int
        The frames' numbers: frame ``f``'s noise draws from its own stream
        (``seed``, ``f``), so the file does not depend on chunking.
    seed : int

    Returns
    -------
    xarray.Dataset
        ``<marker>_x``, ``<marker>_y`` (float32; m), dims ``chain, draw, frame``:
        the marker's model position at each draw plus N(0, sigma^2) noise per
        coordinate, the likelihood's own. For a marker missing in a frame,
        the honest fill of the gap.
    """
    from bayesik.kinematics import clustered_markers

    predicted = clustered_markers(q, model)  # (C, N, B, M, 2)
    return _with_noise(predicted, sigma_m, frames, seed, model.marker_names, {"units": "m"})


def _with_noise(predicted, sd_m, frames, seed: int, marker_names, attrs):
    """Predicted markers (C, N, B, M, 2) plus N(0, sd^2) per coordinate (``sd_m``
    broadcastable to (C, N, B)), frame ``f``'s noise from its own stream
    (``seed``, ``f``): the ``posterior_predictive`` dataset."""
    import xarray as xr

    sd = np.broadcast_to(np.asarray(sd_m, dtype=float), predicted.shape[:3])
    shape = predicted.shape[:2] + predicted.shape[3:]
    for i, frame in enumerate(frames):
        noise = np.random.default_rng([seed, int(frame)]).standard_normal(shape)
        predicted[:, :, i] += sd[:, :, i, None, None] * noise
    dims = ("chain", "draw", "frame")
    variables = {
        f"{marker}_{axis}": (dims, predicted[..., k, a].astype(np.float32))
        for k, marker in enumerate(marker_names)
        for a, axis in enumerate("xy")
    }
    coords = {
        "chain": np.arange(predicted.shape[0]),
        "draw": np.arange(predicted.shape[1]),
        "frame": np.asarray(frames, dtype=np.int64),
    }
    return xr.Dataset(variables, coords=coords, attrs=attrs)


def rotation_predictive(model, before_m, q, sigma_m, frames, seed: int):
    """The posterior predictive of a rotation's second-frame markers, as an
    ``xarray.Dataset``: what :func:`chain_predictive` is for a chain.

    Each marker's first-frame reading turned by each draw ``(rx, ry, dphi)``
    about its CoR, plus noise of sd ``sigma sqrt(noise_frames)`` per
    coordinate: the likelihood's own, which takes the first frame as given and
    so carries both frames' noise (``sigma`` is the marker noise sd bayesik
    reports, :func:`~bayesik.models.marker_noise_scale`). NaN where the
    marker is not seen in the first frame.

    Parameters
    ----------
    model : RotationModel
    before_m : ndarray, shape (frames, markers, 2)
        The first frame's markers of these frames.
    q : ndarray, shape (chains, draws, frames, 3)
    sigma_m : ndarray, broadcastable to (chains, draws, frames)
    frames : ndarray of int
        As :func:`chain_predictive`'s (each frame's noise from its own stream).
    seed : int
    """
    from bayesik.kinematics import rotate_about
    from bayesik.models import marker_noise_scale

    before = np.asarray(before_m, dtype=float)[None, None]  # (1, 1, B, M, 2)
    predicted = rotate_about(before, q[..., :2], q[..., 2])  # (C, N, B, M, 2)
    sd = np.asarray(sigma_m, dtype=float) / marker_noise_scale(model)
    attrs = {"units": "m", "frame_predicted": "second"}
    return _with_noise(predicted, sd, frames, seed, model.marker_names, attrs)


class PosteriorWriter:
    """Append posteriors of successive chunks to one InferenceData netCDF file.

    The first chunk creates the file (groups ``posterior``, ``sample_stats``,
    ``observed_data``; the ``frame`` dimension unlimited); later chunks extend
    ``frame``. Read it with ``arviz.from_netcdf(path)``.
    """

    def __init__(self, path, marker_names=None, predictive=None):
        self.path = pathlib.Path(path)
        self.marker_names = marker_names
        self.predictive = predictive
        """``predictive(posterior, frames, block, observed)``: the
        ``posterior_predictive`` dataset of ``frames[block]`` (``observed``: the
        markers :meth:`append` was given; None: no such group)."""
        self._created = False
        self._frames = 0

    def _datasets(self, posterior, frames, observed):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            idata = posterior.to_inference_data(observed)
        for group in idata.groups():
            dataset = idata[group].rename({"pose": "frame"})
            dataset = dataset.assign_coords(frame=np.asarray(frames, dtype=np.int64))
            if group == "observed_data":
                dataset = self._name_marker_dims(dataset)
            yield group, dataset

    def _name_marker_dims(self, dataset):
        renames, coords = {}, {}
        for name in dataset.data_vars:
            renames[f"{name}_dim_1"] = "marker"
            renames[f"{name}_dim_2"] = "axis"
        renames = {k: v for k, v in renames.items() if k in dataset.dims}
        dataset = dataset.drop_vars([k for k in renames if k in dataset.coords]).rename(renames)
        if self.marker_names is not None and "marker" in dataset.dims:
            coords["marker"] = list(self.marker_names)
        if "axis" in dataset.dims:
            coords["axis"] = list("xyz"[: dataset.sizes["axis"]])
        return dataset.assign_coords(coords)

    def append(self, posterior, frames, observed: dict[str, np.ndarray]) -> None:
        """Append the posterior of frames ``frames`` with their observed markers (and
        their predictive markers, :data:`PREDICTIVE_BLOCK_FRAMES` frames at a time)."""
        datasets = dict(self._datasets(posterior, frames, observed))
        if self.predictive is None:
            self.append_datasets(datasets, len(frames))
            return
        for lo in range(0, len(frames), PREDICTIVE_BLOCK_FRAMES):
            block = slice(lo, lo + PREDICTIVE_BLOCK_FRAMES)
            part = {group: data.isel(frame=block) for group, data in datasets.items()}
            part["posterior_predictive"] = self.predictive(posterior, frames, block, observed)
            self.append_datasets(part, len(frames[block]))

    def append_datasets(self, datasets: dict, n_frames: int) -> None:
        """Append the groups ``datasets`` (``{group: xarray.Dataset}``) of ``n_frames``
        frames, as :meth:`append` makes them or a posterior file holds them."""
        frames = range(n_frames)
        if not self._created:
            for i, (group, dataset) in enumerate(datasets.items()):
                # Compressed: per-chain sample statistics are broadcast over draws.
                encoding = {
                    name: {
                        "chunksizes": tuple(
                            min(64, max(len(frames), 1)) if d == "frame" else size
                            for d, size in zip(var.dims, var.shape, strict=True)
                        ),
                        "zlib": True,
                        "complevel": 1,
                        "shuffle": True,
                    }
                    for name, var in dataset.variables.items()
                    if "frame" in var.dims
                }
                dataset.to_netcdf(
                    self.path,
                    mode="w" if i == 0 else "a",
                    group=group,
                    engine="h5netcdf",
                    unlimited_dims=["frame"],
                    encoding=encoding,
                )
            self._created = True
            self._frames = len(frames)
            return
        import h5netcdf

        start, stop = self._frames, self._frames + len(frames)
        with h5netcdf.File(self.path, "a") as handle:
            for group in set(handle.groups) | set(datasets):
                dataset = datasets.get(group)
                target = handle[group]
                target.resize_dimension("frame", stop)
                written = set()
                for name, variable in () if dataset is None else dataset.variables.items():
                    if "frame" not in variable.dims:
                        continue
                    if name not in target.variables:
                        self._add_variable(target, name, variable, start)
                    target.variables[name][_rows(variable.dims, start, stop)] = np.asarray(
                        variable.values
                    )
                    written.add(name)
                # a statistic this chunk lacks is 0 for its frames, as for those before it
                for name, variable in target.variables.items():
                    if "frame" in variable.dimensions and name not in written:
                        where = _rows(variable.dimensions, start, stop)
                        variable[where] = np.zeros_like(variable[where])
        self._frames = stop

    @staticmethod
    def _add_variable(target, name: str, variable, n_before: int) -> None:
        """A variable an earlier chunk lacked (e.g. the NUTS fallback's statistics, when
        only a later chunk fell back): created with 0 for the frames before, which is
        what the posterior itself gives the poses a statistic does not apply to."""
        import xarray as xr

        encoded = xr.conventions.encode_cf_variable(variable)
        chunks = tuple(
            min(64, max(n_before, 1)) if d == "frame" else size
            for d, size in zip(variable.dims, variable.shape, strict=True)
        )
        created = target.create_variable(
            name,
            dimensions=variable.dims,
            dtype=encoded.dtype,
            fillvalue=np.zeros((), dtype=encoded.dtype)[()],
            chunks=chunks,
            compression="gzip",
            compression_opts=1,
            shuffle=True,
        )
        created.attrs.update(encoded.attrs)


def _rows(dims, start: int, stop: int) -> tuple:
    """The index of frames ``start`` to ``stop - 1`` in a variable of dimensions ``dims``."""
    where = [slice(None)] * len(dims)
    where[list(dims).index("frame")] = slice(start, stop)
    return tuple(where)


def merge_posterior_files(paths, out_path, marker_names=None) -> pathlib.Path:
    """Copy the posterior files ``paths`` (each as :class:`PosteriorWriter` writes
    them, of consecutive frames) in order into one at ``out_path``, one file
    in memory at a time."""
    import h5netcdf
    import xarray as xr

    writer = PosteriorWriter(out_path, marker_names)
    for path in paths:
        with h5netcdf.File(path, "r") as handle:
            groups = list(handle.groups)
        datasets = {}
        for group in groups:
            with xr.open_dataset(path, group=group, engine="h5netcdf") as dataset:
                dataset = dataset.load()
            for variable in dataset.variables.values():
                variable.encoding = {}
            datasets[group] = dataset
        writer.append_datasets(datasets, datasets[groups[0]].sizes["frame"])
    return writer.path
