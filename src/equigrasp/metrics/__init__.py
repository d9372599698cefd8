"""Metric kernels shared by the evaluation suite (:mod:`equigrasp.eval`) and dataset building
(:mod:`equigrasp.data`): penetration and contacts (:mod:`~equigrasp.metrics.contact`), Q1 and
force checks (:mod:`~equigrasp.metrics.forces`) and the diversity of a grasp set
(:mod:`~equigrasp.metrics.diversity`). They sit below both, so ``data`` never imports ``eval``."""
