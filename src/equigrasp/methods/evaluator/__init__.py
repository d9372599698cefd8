"""The shared grasp evaluator as a registered trainable (``equigrasp train evaluator``).

The model is :class:`~equigrasp.models.evaluator.GraspEvaluator` (a building block every method
ranks with); its training is :func:`~equigrasp.methods.evaluator_training.train_evaluator`.
It is of kind ``"evaluator"``: :func:`equigrasp.pretrained.load_evaluator` loads it, :func:`equigrasp.load` refuses it.
"""

from __future__ import annotations

import dataclasses

from equigrasp.methods.registry import MethodSpec
from equigrasp.models.evaluator import METHOD, EvaluatorConfig, GraspEvaluator


def add_arguments(parser) -> None:
    """``equigrasp train evaluator``'s own flags."""
    parser.add_argument("--steps-evaluator", type=int, default=4000, help="evaluator steps (4000)")


def train_command(data, out, config: EvaluatorConfig, train, options: dict, log):
    """The registry's train entry: (model, steps) on the labelled grasps of every ``data`` folder."""
    from equigrasp.methods.evaluator_training import train_evaluator

    steps = options["steps_evaluator"]
    model = train_evaluator(list(data), out, config, dataclasses.replace(train, steps=max(1, steps)),
                            val_split=options["val_split"], log=log)
    return model, steps


SPEC = MethodSpec(name="evaluator", summary="the shared grasp evaluator: p(pass the judge | cloud, grasp)",
                  model=GraspEvaluator, config=EvaluatorConfig, train=train_command, add_arguments=add_arguments,
                  kind="evaluator", claims=lambda saved: saved.get("method") == METHOD,
                  tiny={"num_points": 64, "local_points": 16, "point_width": 16, "width": 32, "depth": 2, "dropout": 0.0})
