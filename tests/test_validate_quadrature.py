"""The exact one-plate posteriors (bayesik.validate.quadrature) against a direct grid,
and the high-noise tail check that uses them (bayesik.validate.tails)."""

import dataclasses

import numpy as np
import pytest
from scipy import special

from bayesik import ls
from bayesik.bayes.priors import Custom, Normal, Vague
from bayesik.kinematics import cor_from_translation, translation_from_cor
from bayesik.models import model_by_name
from bayesik.plates import chain_plate_stats, plate_rss, rotation_plate_stats
from bayesik.simulate import DESIGNS, simulate
from bayesik.units import MM
from bayesik.validate import quadrature, tails
from bayesik.validate.quadrature import exact_marginals

PROBS = (0.025, 0.25, 0.5, 0.75, 0.975)


def sigma_integrated_log_weight(rss, n_coords, prior):
    """log of int exp(-n_c s - RSS e^{-2s} / 2) ds over the prior's range of s =
    log sigma, up to a constant: (RSS / 2)^(-n_c / 2) Gamma(n_c / 2) times a
    difference of regularised incomplete gammas."""
    a = n_coords / 2
    low, high = prior.log_sigma_low[0], prior.log_sigma_high[0]
    upper = special.gammainc(a, rss * np.exp(-2 * low) / 2)
    lower = special.gammainc(a, rss * np.exp(-2 * high) / 2)
    with np.errstate(divide="ignore"):  # far nodes: a zero weight
        return -a * np.log(rss) + np.log(upper - lower)


def direct_translation_grid_quantiles(obs, prior, exact, n=121):
    """The same under the flat translation (``translation_measure``), from a 3-D grid
    over (angle, the plate's offset u from its centre given the angle), flat in
    both: the translation is ``c(angle) + u`` and the CoR its fixed point, kept
    inside the prior's box; the CoR's quantiles are the weighted nodes' own."""
    stats = rotation_plate_stats(obs)
    plate = tuple(field[0, 0] for field in stats)
    count, _, _, _, ybar, lbar = plate
    spread = 12 * exact.quantiles[-1, 3] * np.sqrt(2) / np.sqrt(count)  # 12 sd at sigma's 97.5%
    low = max(prior.a[0, 2], exact.mean[2] - 12 * exact.sd[2])
    high = min(prior.b[0, 2], exact.mean[2] + 12 * exact.sd[2])
    angle, ux, uy = np.meshgrid(
        np.linspace(low, high, 2 * n), *(np.linspace(-spread, spread, n),) * 2, indexing="ij"
    )
    c, s = np.cos(angle), np.sin(angle)
    centre = np.stack(
        [ybar[0] - (c * lbar[0] - s * lbar[1]), ybar[1] - (s * lbar[0] + c * lbar[1])]
    )
    translation = np.moveaxis(centre + np.stack([ux, uy]), 0, -1)
    cor = cor_from_translation(translation, angle)
    rss = plate_rss(plate, translation[..., 0], translation[..., 1], angle)
    log_w = sigma_integrated_log_weight(rss, 2 * float(count), prior)
    inside = np.all((cor >= prior.a[0, :2]) & (cor <= prior.b[0, :2]), axis=-1)
    w = np.where(inside, np.exp(log_w - log_w.max()), 0.0)
    out = np.empty((len(PROBS), 3))
    for j in range(2):
        order = np.argsort(cor[..., j], axis=None)
        cdf = np.cumsum(w.ravel()[order])
        out[:, j] = np.interp(PROBS, cdf / cdf[-1], cor[..., j].ravel()[order])
    marginal = w.sum(axis=(1, 2))
    cdf = np.cumsum(marginal) - marginal / 2
    out[:, 2] = np.interp(PROBS, cdf / marginal.sum(), angle[:, 0, 0])
    return out


def direct_grid_quantiles(obs, prior, exact, n=161):
    """Quantiles of each pose parameter from a 3-D grid over (x, y, angle), sigma
    integrated in closed form: int exp(-n_c s - RSS e^{-2s} / 2) ds over the prior's
    range of s = log sigma is (RSS / 2)^(-n_c / 2) Gamma(n_c / 2) times a difference
    of regularised incomplete gammas. Independent of the module's (angle, sigma) grid
    and its analytic position integral."""
    rotation = obs.model.kind == "rotation"
    stats = rotation_plate_stats(obs) if rotation else chain_plate_stats(obs)
    plate = tuple(field[0, 0] for field in stats)
    n_coords = 2 * float(stats.count[0, 0])
    axes = []
    for j in range(3):
        low = max(prior.a[0, j], exact.mean[j] - 12 * exact.sd[j])
        high = min(prior.b[0, j], exact.mean[j] + 12 * exact.sd[j])
        axes.append(np.linspace(low, high, n))
    x, y, angle = np.meshgrid(*axes, indexing="ij")
    if rotation:
        origin = translation_from_cor(np.stack([x, y], axis=-1), angle)
        x, y = origin[..., 0], origin[..., 1]
    rss = plate_rss(plate, x, y, angle)
    log_w = sigma_integrated_log_weight(rss, n_coords, prior)
    w = np.exp(log_w - log_w.max())
    out = np.empty((len(PROBS), 3))
    for j, other in enumerate([(1, 2), (0, 2), (0, 1)]):
        marginal = w.sum(axis=other)
        cdf = np.cumsum(marginal) - marginal / 2
        out[:, j] = np.interp(PROBS, cdf / marginal.sum(), axes[j])
    return out


@pytest.mark.parametrize(
    "name, design, measure",
    [
        ("chain1", tails.HIGH_NOISE, "translation"),
        ("chain1", dataclasses.replace(DESIGNS["code-2021"], sigma_range_m=(1 * MM, 1 * MM)), ""),
        ("rotation", tails.HIGH_NOISE, "translation"),
        ("rotation", tails.HIGH_NOISE, "cor"),
    ],
)
def test_exact_quantiles_match_a_direct_grid(name, design, measure):
    model = model_by_name(name)
    _, obs = simulate(model, design, 1, seed=5)
    laplace = ls.estimate("ls", obs)
    prior = Vague(rotation_measure=measure or "translation").arrays(
        model.angle_mask, laplace, laplace
    )
    on_translation = measure == "translation" and name != "chain1"
    assert (prior.translation_measure is not None) == on_translation
    (exact,) = exact_marginals(obs, prior, PROBS)
    if prior.translation_measure is not None:
        direct = direct_translation_grid_quantiles(obs, prior, exact)
    else:
        direct = direct_grid_quantiles(obs, prior, exact)
    # the direct grid's own error: a step of 24 sd / 160 moves a quantile by up
    # to ~0.01 sd (at 281 steps the two agree to 0.003-0.01 sd even for an 8 deg
    # turn, whose CoR posterior is a curved funnel)
    np.testing.assert_allclose((direct - exact.quantiles[:, :3]) / exact.sd[:3], 0.0, atol=0.015)


def test_exact_marginals_are_ordered_and_sigma_is_the_marker_noise(monkeypatch):
    # the rotation's sigma is the marker noise sd: the residual's over sqrt(2); a
    # coarser grid (this test is not about precision)
    monkeypatch.setattr(quadrature, "ANGLE_NODES", 401)
    monkeypatch.setattr(quadrature, "LOG_SIGMA_NODES", 101)
    model = model_by_name("rotation")
    _, obs = simulate(model, tails.HIGH_NOISE, 1, seed=2)
    laplace = ls.estimate("ls", obs)
    prior = Vague().arrays(model.angle_mask, laplace, laplace)
    (exact,) = exact_marginals(obs, prior, PROBS)
    assert np.all(np.diff(exact.quantiles, axis=0) > 0)
    assert exact.quantiles[0, 3] < laplace.sigma_hat_m[0] / np.sqrt(2) < exact.quantiles[-1, 3]
    # a wider sigma range changes nothing the data decide, except a little of
    # sigma's upper tail: flat on the translation, no box truncates the CoR's
    # integral at large sigma, so sigma's tail is that of sigma^-(n - 3) (the
    # 97.5% quantile moves 0.007 sd when the range's top goes from 10 to 27
    # sigma-hat; flat on the CoR, under 0.002 sd)
    wider = prior._replace(log_sigma_high=prior.log_sigma_high + 1.0)
    (again,) = exact_marginals(obs, wider, PROBS)
    moved = (again.quantiles - exact.quantiles) / exact.sd
    np.testing.assert_allclose(moved[:-1], 0.0, atol=2e-3)
    np.testing.assert_allclose(moved[-1], 0.0, atol=1e-2)
    assert moved[-1, 3] > 0  # the tail grows with the range


def test_exact_marginals_refuse_what_they_cannot_integrate():
    chain2 = model_by_name("chain2")
    _, obs = simulate(chain2, "code-2021", 1, seed=0)
    laplace = ls.estimate("ls", obs)
    with pytest.raises(ValueError, match="chain1 and the rotation"):
        exact_marginals(obs, Vague().arrays(chain2.angle_mask, laplace, laplace))
    chain1 = model_by_name("chain1")
    _, obs = simulate(chain1, "code-2021", 1, seed=0)
    laplace = ls.estimate("ls", obs)
    normal = Custom({"rx": Normal(0.0, 0.01)}).arrays(chain1.angle_mask, laplace, laplace)
    with pytest.raises(ValueError, match="uniform pose priors"):
        exact_marginals(obs, normal)


def test_the_high_noise_checks_are_judged_and_reported(monkeypatch):
    from bayesik.validate import report

    # a coarser exact grid (about 3x faster): on these poses (chain1's reference
    # and the stress design's) it moves no quantile by more than 0.0013 of the
    # reference's sd (95% width / 3.92), far inside the 10% width tolerance below
    monkeypatch.setattr(quadrature, "ANGLE_NODES", 801)
    monkeypatch.setattr(quadrature, "LOG_SIGMA_NODES", 201)
    cells, routing = tails.tail_table("chain1", n_poses=2, n_seeds=4, seed=3)
    assert len(cells) == 2 * len(PROBS) * 4
    assert set(cells["param"]) == {"rx", "ry", "phi1", "sigma"}
    assert np.isfinite(cells[["bias", "bias_se", "mcse_reported", "spread"]].to_numpy()).all()
    assert (cells["bias_se"] > 0).all() and (cells["width_reference"] > 0).all()
    assert 0.0 <= routing["nuts"] <= 1.0 and 0.0 <= routing["extended"] <= 1.0
    summary = tails.tail_summary(cells)
    assert list(summary["quantile"]) == list(PROBS)
    # a 95% interval's width is estimated to within a few percent at any rate
    assert summary["width_error"].abs().max() < 0.1
    stress = tails.stress_coverage(n_poses=2, seed=1)
    assert list(stress["param"]) == ["rx", "ry", "dphi", "sigma"]
    for column in ("coverage_sampler", "coverage_exact", "verdicts_agree"):
        assert stress[column].between(0, 1).all()
    tables = {
        "tails": cells.assign(**routing),
        "tails_summary": summary,
        "stress": stress,
    }
    rows = report._judge_tails(tables)
    assert [row[0] for row in rows] == ["6a. tails at σ = 10 mm", "6b. rotation stress design"]
    assert all(isinstance(row[3], bool) for row in rows)
    config = {
        "sizes": {"tail_poses": 2, "tail_seeds": 2, "tail_reference_chains": 4, "stress_poses": 2}
    }
    text = "\n".join(report._tails_markdown(tables, config))
    assert "## 6a. Tails at high noise" in text and "## 6b. Rotation stress design" in text
