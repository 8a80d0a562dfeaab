"""Uncertainty quantification: the paper's two-stage scheme, on scores, not models.

Stage 1 (:mod:`uq.risk`) certifies predictions whose confidence clears a threshold
``λ̂`` chosen so that, with probability ≥ 1 − δ over calibration, certified predictions
are wrong with probability ≤ α. Stage 2 (:mod:`uq.conformal`) gives the rest split
conformal prediction sets with coverage ≥ 1 − ε. :mod:`uq.two_stage` ties them
together (``calibrate`` → ``TwoStage.certify``), :mod:`uq.artifact` saves and verifies
calibrations as JSON, :mod:`uq.evaluation` and :mod:`uq.report` check and report them,
:mod:`uq.scores` reads score files. Pure numpy/scipy; matplotlib only in ``uq.report``.

Typical use by the mission controller::

    from coglance.uq import load
    model = load("calibration/allocation.json", class_names=["ground", "either", "both"])
    outcome = model.certify(softmax_vector)       # Certified | Abstained
    outcomes = model.certify(softmax_batch)       # list, one per row
"""

from __future__ import annotations

from coglance.uq.artifact import ArtifactError, load, save
from coglance.uq.conformal import ConformalCalibration, calibrate_conformal, conformal_quantile
from coglance.uq.evaluation import Evaluation, evaluate
from coglance.uq.risk import RiskCalibration, calibrate_risk, clopper_pearson_upper
from coglance.uq.two_stage import (
    Abstained,
    Certification,
    CertificationBatch,
    Certified,
    TwoStage,
    calibrate,
)

__all__ = [
    "Abstained",
    "ArtifactError",
    "Certification",
    "CertificationBatch",
    "Certified",
    "ConformalCalibration",
    "Evaluation",
    "RiskCalibration",
    "TwoStage",
    "calibrate",
    "calibrate_conformal",
    "calibrate_risk",
    "clopper_pearson_upper",
    "conformal_quantile",
    "evaluate",
    "load",
    "save",
]
