"""Metrics and reports for any grasp generator on any objects.

>>> from equigrasp.eval import evaluate, shake_judge
>>> report = evaluate(generator, object_ids, judge=shake_judge("default"), n=100)
>>> report.write("eval_out")   # report.json, report.md, success_by_object.png, penetration_hist.png

Modules: :mod:`~equigrasp.eval.judge` (verdicts, success rates), :mod:`~equigrasp.metrics.contact`
(penetration, contacts), :mod:`~equigrasp.metrics.forces` (Q1, friction, wrench),
:mod:`~equigrasp.metrics.diversity`, :mod:`~equigrasp.eval.distribution` (coverage, EMD),
:mod:`~equigrasp.eval.equivariance`, :mod:`~equigrasp.eval.report`, :mod:`~equigrasp.eval.evaluate`.
"""

from equigrasp.eval.distribution import (
    PoseDistance,
    coverage,
    earth_movers_distance,
    pose_distance_matrix,
)
from equigrasp.metrics.diversity import (
    diversity,
    joint_std,
    pca_explained_variance,
    rotation_diversity_deg,
)
from equigrasp.eval.equivariance import EquivarianceConfig, measure_equivariance
from equigrasp.eval.evaluate import EvalConfig, evaluate
from equigrasp.eval.judge import DIRECTIONS, JudgeOutcome, success_rates
from equigrasp.progress import Progress
from equigrasp.eval.report import ObjectResult, Report
from equigrasp.eval.shake import shake_judge

__all__ = [
    "DIRECTIONS", "EquivarianceConfig", "EvalConfig", "JudgeOutcome", "ObjectResult", "PoseDistance",
    "Progress", "Report", "coverage", "diversity", "earth_movers_distance", "evaluate", "joint_std",
    "measure_equivariance", "pca_explained_variance", "pose_distance_matrix",
    "rotation_diversity_deg", "shake_judge", "success_rates",
]
