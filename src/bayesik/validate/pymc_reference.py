"""Optional: the vague-prior posterior of a chain pose sampled by PyMC, against the default sampler.

PyMC is not a dependency (``pip install 'bayesik[pymc]'``); this module imports
it only when called. The model is written out independently of
:mod:`bayesik.bayes`: markers ~ N(forward kinematics, sigma^2), r uniform
+-100 mm about the LS estimate, angles uniform on the circle about it, sigma
log-uniform over [0.1, 10] sigma-hat (the ``vague`` prior).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from bayesik import ls
from bayesik.bayes import fit_posterior
from bayesik.models import MODEL_NAMES, model_by_name
from bayesik.simulate import simulate
from bayesik.validate.reference import QUANTILES, summaries
from bayesik.validate.stats import check_seed


def pymc_draws(obs, pose: int, seed: int, draws: int = 2000, chains: int = 4):
    """PyMC NUTS draws of one chain pose: ``q`` (chains, draws, p) and ``sigma`` (chains, draws)."""
    import pymc as pm
    import pytensor.tensor as pt

    model = obs.model
    centre = ls.estimate("ls", obs.subset([pose]))
    q_ls, sigma_hat = centre.q[0], float(centre.sigma_hat_m[0])
    observed = obs.markers_m[pose]
    local = model.markers_local_m
    segment = model.marker_segment
    with pm.Model():
        r = pm.Uniform("r", lower=q_ls[:2] - 0.1, upper=q_ls[:2] + 0.1, shape=2)
        phi = pm.Uniform("phi", lower=q_ls[2:] - np.pi, upper=q_ls[2:] + np.pi, shape=model.n_links)
        log_sigma = pm.Uniform("log_sigma", np.log(0.1 * sigma_hat), np.log(10 * sigma_hat))
        psi = pt.cumsum(phi)
        joints = [r]
        for i in range(model.n_links - 1):
            step = model.lengths_m[i] * pt.stack([pt.cos(psi[i]), pt.sin(psi[i])])
            joints.append(joints[-1] + step)
        predicted = []
        for k in range(model.n_markers):
            i = int(segment[k])
            c, s = pt.cos(psi[i]), pt.sin(psi[i])
            lx, ly = local[k]
            predicted.append(joints[i] + pt.stack([c * lx - s * ly, s * lx + c * ly]))
        pm.Normal("markers", mu=pt.stack(predicted), sigma=pt.exp(log_sigma), observed=observed)
        trace = pm.sample(
            draws=draws,
            tune=1000,
            chains=chains,
            random_seed=seed,
            progressbar=False,
            initvals={"r": q_ls[:2], "phi": q_ls[2:], "log_sigma": np.log(sigma_hat)},
        )
    post = trace.posterior
    q = np.concatenate([post["r"].values, post["phi"].values], axis=-1)
    return q, np.exp(post["log_sigma"].values)


def compare_with_pymc(model_name: str = "chain1", n_poses: int = 3, seed: int = 0):
    """z-scores of the default sampler's means and quantiles against PyMC's, per pose and param."""
    model = model_by_name(model_name)
    index = MODEL_NAMES.index(model_name)
    _, obs = simulate(model, "code-2021", n_poses, seed=check_seed(seed, "reference", index, 3))
    ours = fit_posterior(obs, seed=check_seed(seed, "reference", index, 4))
    rows = []
    for pose in range(n_poses):
        q, sigma = pymc_draws(obs, pose, check_seed(seed, "reference", index, 5 + pose))
        theirs = summaries(q[None], sigma[None])
        mine = summaries(ours.draws[pose : pose + 1], ours.sigma_draws[pose : pose + 1])
        for stat in ("mean",) + tuple(f"q{p}" for p in QUANTILES):
            value, mcse = mine[stat]
            ref, ref_mcse = theirs[stat]
            z = (value - ref) / np.sqrt(mcse**2 + ref_mcse**2)
            for j, name in enumerate(model.param_names + ("sigma",)):
                rows.append({"pose": pose, "param": name, "stat": stat, "z": float(z[0, j])})
    return pd.DataFrame(rows)
