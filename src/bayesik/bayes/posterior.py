"""Posterior draws of a batch of poses and their summaries."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from bayesik.bayes import diagnostics
from bayesik.bayes.quantiles import draw_quantile
from bayesik.kinematics import wrap_angles

RHAT_MAX = 1.01
"""R-hat above this flags a pose (Vehtari et al. 2021)."""

ESS_MIN = 400
"""Bulk or tail ESS below this flags a pose (100 per chain for 4 chains)."""


class ReadOnlyDict(dict):
    """A dict that refuses changes (and pickles, unlike ``types.MappingProxyType``)."""

    def _refuse(self, *args, **kwargs):
        raise TypeError("a Posterior's sample_stats cannot be changed; build a new Posterior")

    __setitem__ = __delitem__ = clear = pop = popitem = setdefault = update = _refuse

    def __reduce__(self):
        return ReadOnlyDict, (dict(self),)


def _read_only(value, copy: bool = True) -> np.ndarray:
    """``value`` as an array that cannot be written (a copy unless ``copy`` is False)."""
    array = np.array(value) if copy else np.asarray(value).view()
    array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False)
class Posterior:
    """MCMC draws for a batch of poses, with estimates, intervals and diagnostics.

    Parameters
    ----------
    sampler : str
        Name of the sampler that made the draws.
    prior : str
        Name of the prior.
    param_names : tuple of str
    angle_mask : ndarray of bool, shape (p,)
    draws : ndarray, shape (n_poses, n_chains, n_draws, p)
        Pose draws (m, rad); angles contiguous (unwrapped about a reference),
        so summaries need no circular statistics. :func:`~bayesik.bayes.fit_posterior`
        gives a view of draws stored components first, (n_poses,
        p, n_chains, n_draws), the layout its diagnostics and quantiles read.
    sigma_draws : ndarray, shape (n_poses, n_chains, n_draws)
        Marker noise sd draws (m).
    duration_s : float
        Wall time of the batch's sampling and of its diagnostics (computed as
        the draws arrive, while the sampler goes on), compile time excluded (s).
    compile_s : float
        Compile (JIT) time spent for this batch (s); 0 when cached.
    sample_stats : dict of str to ndarray
        Per-pose sampler statistics, each of shape (n_poses,) or
        (n_poses, n_chains): e.g. ``acceptance_rate``, ``n_divergent``,
        ``extended`` (True where the default sampler's pilot mixed too slowly
        and the pose was drawn again by an IMH chain four times as long),
        ``fallback`` (True where its proposal did not fit and NUTS drew the
        pose), ``pilot_mixes`` (the pilot's verdict) and ``low_dof`` (one
        residual degree of freedom: never given to NUTS).
        Held read-only.
    diagnostics : (rhat, ess_bulk, ess_tail), optional
        Each of shape (n_poses, p + 1), when already computed (as
        :func:`~bayesik.bayes.fit_posterior` computes them while it samples);
        otherwise computed here. See :attr:`rhat`.

    A posterior never changes once built: :meth:`with_resampled` and
    :meth:`subset` make new ones.
    """

    sampler: str
    prior: str
    param_names: tuple[str, ...]
    angle_mask: np.ndarray
    draws: np.ndarray
    sigma_draws: np.ndarray
    duration_s: float
    compile_s: float = 0.0
    sample_stats: dict = field(default_factory=dict)
    diagnostics: tuple | None = None

    def __post_init__(self):
        stats = {name: _read_only(value) for name, value in dict(self.sample_stats).items()}
        object.__setattr__(self, "sample_stats", ReadOnlyDict(stats))
        for name in ("draws", "sigma_draws"):
            object.__setattr__(self, name, _read_only(getattr(self, name), copy=False))
        if self.diagnostics is None:
            diagnostics_found = self._compute_diagnostics()
        else:
            diagnostics_found = self.diagnostics
        object.__setattr__(self, "diagnostics", tuple(_read_only(v) for v in diagnostics_found))

    @property
    def n_poses(self) -> int:
        return self.draws.shape[0]

    @property
    def duration_per_pose_s(self) -> float:
        return self.duration_s / max(self.n_poses, 1)

    @property
    def diagnostic_names(self) -> tuple[str, ...]:
        """Names of the columns of :attr:`rhat`, :attr:`ess_bulk`, :attr:`ess_tail`."""
        return self.param_names + ("sigma",)

    @cached_property
    def mean(self) -> np.ndarray:
        """Posterior means, the B-IK estimate, shape (n, p); angles wrapped to [-pi, pi)."""
        return wrap_angles(self.draws.mean(axis=(1, 2)), self.angle_mask)

    @cached_property
    def sd(self) -> np.ndarray:
        """Posterior standard deviations, shape (n, p)."""
        return self.draws.std(axis=(1, 2), ddof=1)

    def interval(self, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
        """Equal-tailed credible interval, each bound of shape (n, p).

        Angle bounds lie on the same branch as :attr:`mean` (so ``low <= mean
        <= high``); they may fall outside [-pi, pi) near the wrap.
        """
        if not 0 < level < 1:
            raise ValueError(f"level must be in (0, 1), got {level}")
        tail = (1 - level) / 2
        low, high = draw_quantile(self._rows(self.draws), [tail, 1 - tail], axis=-1)
        shift = np.where(self.angle_mask, self.mean - self.draws.mean(axis=(1, 2)), 0.0)
        return low + shift, high + shift

    @cached_property
    def sigma_mean(self) -> np.ndarray:
        """Posterior mean of the marker noise sd, shape (n,) (m)."""
        return self.sigma_draws.mean(axis=(1, 2))

    def sigma_interval(self, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
        tail = (1 - level) / 2
        flat = self.sigma_draws.reshape(self.n_poses, -1)
        low, high = draw_quantile(flat, [tail, 1 - tail], axis=-1)
        return low, high

    def _rows(self, draws: np.ndarray) -> np.ndarray:
        """``draws`` (n, chains, draws, p) as (n, p, chains * draws): a view when
        they are stored components first, as :func:`~bayesik.bayes.fit_posterior` stores them."""
        return np.moveaxis(draws, -1, 1).reshape(self.n_poses, draws.shape[-1], -1)

    def components_first(self) -> np.ndarray:
        """(n, p + 1, chains, draws): pose and sigma draws, rows of one pose and
        quantity contiguous, as the diagnostics read them."""
        n, n_chains, n_draws, p = self.draws.shape
        rows = np.empty((n, p + 1, n_chains, n_draws))
        rows[:, :p] = np.moveaxis(self.draws, -1, 1)
        rows[:, p] = self.sigma_draws
        return rows

    def _compute_diagnostics(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return diagnostics.summary(self.components_first())

    @property
    def rhat(self) -> np.ndarray:
        """Rank-normalised split R-hat, shape (n, p + 1) (pose parameters, then sigma)."""
        return self.diagnostics[0]

    @property
    def ess_bulk(self) -> np.ndarray:
        """Bulk ESS, shape (n, p + 1)."""
        return self.diagnostics[1]

    @property
    def ess_tail(self) -> np.ndarray:
        """Tail ESS, shape (n, p + 1)."""
        return self.diagnostics[2]

    def converged(self, rhat_max: float = RHAT_MAX, ess_min: float = ESS_MIN) -> np.ndarray:
        """True for poses whose every parameter passes R-hat and both ESS checks, shape (n,)."""
        return (
            np.all(self.rhat <= rhat_max, axis=-1)
            & np.all(self.ess_bulk >= ess_min, axis=-1)
            & np.all(self.ess_tail >= ess_min, axis=-1)
        )

    def subset(self, index) -> Posterior:
        """The posterior of poses ``index`` (slice or index array)."""
        stats = {k: np.asarray(v)[index] for k, v in self.sample_stats.items()}
        n_sub = len(np.arange(self.n_poses)[index])
        return Posterior(
            self.sampler,
            self.prior,
            self.param_names,
            self.angle_mask,
            self.draws[index],
            self.sigma_draws[index],
            self.duration_s * n_sub / max(self.n_poses, 1),
            self.compile_s,
            stats,
            tuple(np.asarray(value)[index] for value in self.diagnostics),
        )

    def with_resampled(
        self, index, rows: np.ndarray, stats: dict, duration_s: float, compile_s: float, mark: str
    ) -> Posterior:
        """A new posterior with the poses ``index`` drawn again.

        Parameters
        ----------
        index : ndarray of int
            The poses replaced.
        rows : ndarray, shape (len(index), p + 1, n_chains, n_draws)
            Their new draws, components first (pose parameters, then sigma).
        stats : dict of str to ndarray
            Their sampler statistics (poses first); statistics the others lack
            are 0 for them.
        duration_s, compile_s : float
            What the resampling took (added to this posterior's).
        mark : str
            The name of the boolean statistic that says which poses were
            replaced (e.g. ``"fallback"``).
        """
        index = np.asarray(index)
        p = len(self.param_names)
        full = np.concatenate([np.moveaxis(self.draws, -1, 1), self.sigma_draws[:, None]], axis=1)
        full[index] = rows
        merged = dict(self.sample_stats)
        for key, value in stats.items():
            whole = np.zeros((self.n_poses,) + np.shape(value)[1:])
            if key in merged:
                whole[:] = merged[key]
            whole[index] = value
            merged[key] = whole
        marked = np.zeros(self.n_poses, dtype=bool)
        marked[index] = True
        merged[mark] = marked
        # the diagnostics of the poses kept are known: compute only the replaced ones'
        known = tuple(np.array(value) for value in self.diagnostics)
        for whole, part in zip(known, diagnostics.summary(rows), strict=True):
            whole[index] = part
        return Posterior(
            self.sampler,
            self.prior,
            self.param_names,
            self.angle_mask,
            np.moveaxis(full[:, :p], 1, -1),
            full[:, p],
            self.duration_s + duration_s,
            self.compile_s + compile_s,
            merged,
            known,
        )

    def to_inference_data(self, observed_markers: dict[str, np.ndarray] | None = None):
        """Export to ArviZ ``InferenceData`` (posterior, sample_stats, observed_data).

        Variables have dims ``(chain, draw, pose)``; no group holds any truth.

        Parameters
        ----------
        observed_markers : dict of str to ndarray, optional
            Observed marker arrays (e.g. ``{"markers": obs.markers_m}``), each
            with poses first.
        """
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            import arviz as az

        posterior = {
            name: np.moveaxis(self.draws[..., j], 0, -1) for j, name in enumerate(self.param_names)
        }
        posterior["sigma"] = np.moveaxis(self.sigma_draws, 0, -1)
        dims = {name: ["pose"] for name in posterior}
        stats = {}
        n_chains, n_draws = self.draws.shape[1:3]
        for name, value in self.sample_stats.items():
            value = np.asarray(value)
            if value.ndim == 2 and value.shape[1] == n_chains:
                value = value.T[:, None, :]  # per (pose, chain): broadcast over draws
            elif value.ndim == 1:
                value = value[None, None, :]  # per pose: broadcast over chains and draws
            else:
                continue
            stats[name] = np.array(np.broadcast_to(value, (n_chains, n_draws, self.n_poses)))
            dims[name] = ["pose"]
        observed = {}
        for name, value in (observed_markers or {}).items():
            observed[name] = np.asarray(value)
            dims[name] = ["pose"] + [f"{name}_dim_{i}" for i in range(1, np.ndim(value))]
        attrs = {
            "sampler": self.sampler,
            "prior": self.prior,
            "duration_s": self.duration_s,
            "compile_s": self.compile_s,
            "units": "m, rad",
        }
        return az.from_dict(
            posterior=posterior,
            sample_stats=stats or None,
            observed_data=observed or None,
            dims=dims,
            coords={"pose": np.arange(self.n_poses)},
            attrs=attrs,
        )
