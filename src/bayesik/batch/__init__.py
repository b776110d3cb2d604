"""Many trials at once: ``bayesik batch`` over a manifest or a glob, serially or on Dask.

=========================  ====================================================
module                     what it holds
=========================  ====================================================
:mod:`.manifest`           a session's trials: :func:`read_manifest`,
                           :func:`trials_from_glob`
:mod:`.session`            :func:`run_session`: plan, tasks, the session table
                           and figure
=========================  ====================================================
"""

from bayesik._lazy import lazy_exports

_EXPORTS = {
    "ManifestError": "bayesik.batch.manifest",
    "Trial": "bayesik.batch.manifest",
    "read_manifest": "bayesik.batch.manifest",
    "trials_from_glob": "bayesik.batch.manifest",
    "SessionOptions": "bayesik.batch.session",
    "SessionResult": "bayesik.batch.session",
    "run_session": "bayesik.batch.session",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
