"""Fitting a user's recording: every frame by LS and B-IK, with a status per frame.

=========================  ====================================================
module                     what it holds
=========================  ====================================================
:mod:`.options`            :class:`FitOptions`, and the prior a model file asks
                           for (:func:`prior_for`)
:mod:`.run`                the pipeline, :func:`fit_recording`, chunk by chunk
                           (or :func:`fit_part` and :func:`join_parts`, a
                           recording in parts fitted elsewhere)
:mod:`.cluster`            the same stages for a 3D cluster
:mod:`.status`             the registry of per-frame status flags
:mod:`.table`              the per-frame table, ``estimates.csv``
:mod:`.posterior_file`     ``posterior.nc``, appended chunk by chunk
:mod:`.figure`             ``estimates.png``
:mod:`.write`              :func:`write_fit`: all of it into a folder, all or
                           nothing
:mod:`.trajectory`         ``fit --trajectory``: a chain's recording as one
                           trajectory, its velocities and predictive markers
:mod:`.heldout`            held-out-marker calibration, per frame and as a
                           trajectory (no truth needed)
=========================  ====================================================

The names below are loaded on first use (the command line reads the options
without loading the pipeline).
"""

from bayesik._lazy import lazy_exports

_EXPORTS = {
    "CHUNK_FRAMES": "bayesik.recording.options",
    "PRIOR_CHOICES": "bayesik.recording.options",
    "FitOptions": "bayesik.recording.options",
    "prior_for": "bayesik.recording.options",
    "FitPart": "bayesik.recording.run",
    "FitResult": "bayesik.recording.run",
    "fit_part": "bayesik.recording.run",
    "fit_recording": "bayesik.recording.run",
    "join_parts": "bayesik.recording.run",
    "status_counts": "bayesik.recording.write",
    "write_fit": "bayesik.recording.write",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
