"""Check 4: rotation estimators are invariant to moving the scene; the CoR against the angle.

Family-wise judgements: where a test makes K comparisons, each is held at the
Bonferroni level 1 - 0.01 / K, so a correct engine fails the whole test by
chance with probability at most 1% (the seeds are fixed, so a pass repeats).
"""

import numpy as np
import pytest

from bayesik.validate import rotation
from bayesik.validate.stats import bonferroni_level, two_sided_z

# ---------------------------------------------------------------- 4. rotation geometry


def test_rotation_ls_estimators_are_invariant_to_moving_the_scene():
    table = rotation.invariance_table(n_sims=64, seed=0, methods=rotation.LS_METHODS)
    # Exact up to rounding: the scene spans ~1.5 m, double precision resolves
    # 2e-16 m there; the CoR solve amplifies by its condition number
    # (1 / (2 sin(dphi / 2))^2 <= 4 at dphi >= 30 deg) and Halvorsen's normal
    # equations square it again: < 1e-12 m (or rad) with a wide margin
    assert (table["max_abs_change"] < 1e-12).all(), table
    assert (table["max_abs_error_change"] < 1e-12).all()


@pytest.mark.slow
def test_bik_is_invariant_to_moving_the_scene():
    table = rotation.invariance_table(n_sims=16, seed=0, methods=("bayes",))
    translated = table[table["transform"] == "translate"]
    # Same seed, translated scene: the independence sampler's draws repeat to
    # rounding (the prior box and the standardisation move with the LS estimate)
    assert (translated["max_abs_change_not_fallback"] < 1e-12).all()
    assert (translated["n_not_fallback"] > 0).all()
    # everything else agrees within Monte Carlo error: 16 poses x 3 parameters
    # x 3 transforms, family-wise 99%
    z_max = two_sided_z(bonferroni_level(0.99, 16 * 3 * 3))
    assert (table["max_z"] <= z_max).all(), table


def test_cor_error_grows_as_the_rotation_shrinks():
    table = rotation.cor_error_vs_dphi(n_sims=2000, seed=0, methods=rotation.LS_METHODS)
    for method, rows in table.groupby("method"):
        rms = rows.sort_values("dphi_deg")["rms_cor_error_m"].to_numpy()
        # strictly decreasing in dphi: consecutive angles differ by >= 24% in
        # theory, 15 SE of the RMS with n = 2000 (SE of an RMS: <= 1.6%)
        assert np.all(np.diff(rms) < 0), method
    efficient = table[table["method"].isin(["ls", "soderkvist"]) & (table["dphi_deg"] >= 10)]
    # ls and Soderkvist are the ML estimate (the same objective, reparametrised):
    # within 10% (6 SE) of the first-order RMS sqrt(tr 2 sigma^2 (J^T J)^-1_rr);
    # below 10 deg the dphi error (~1.4%/deg of dphi) makes first order too optimistic
    assert np.all(np.abs(efficient["ratio"] - 1) < 0.10), efficient
    ls_rows = table[table["method"] == "ls"]["rms_cor_error_m"].to_numpy()
    soderkvist_rows = table[table["method"] == "soderkvist"]["rms_cor_error_m"].to_numpy()
    np.testing.assert_allclose(ls_rows, soderkvist_rows, rtol=1e-6)
    # Halvorsen is not efficient: never below the bound (beyond 5 SE)
    halvorsen = table[table["method"] == "halvorsen"]
    assert np.all(halvorsen["ratio"] > 1 - 5 * halvorsen["rms_se_m"] / halvorsen["theory_rms_m"])
