"""Statistical validity: checks that the numbers of LS-IK and B-IK are right.

==========================  ===================================================
module                      check
==========================  ===================================================
:mod:`.efficiency`          1. LS error covariance attains the Cramér–Rao bound
:mod:`.calibration`         2a. truth-blind credible intervals cover at nominal
:mod:`.sbc`                 2b. simulation-based calibration rank histograms
:mod:`.reference`           3. default sampler vs long NUTS runs (and PyMC)
:mod:`.rotation`            4. rotation estimators invariant to moving the
                            scene; CoR error against the rotation angle
:mod:`.priors_tell`         5. oracle prior beats LS, vague prior does not
:mod:`.report`              runs them all, writes ``validate.md`` and figures
==========================  ===================================================

Each check returns a tidy table (compute), and its ``plot_*`` function draws
one from it (draw). The checks hold both truths and estimates, like
:mod:`bayesik.study`; the estimators never see a truth except through the
named oracle of check 5.
"""
