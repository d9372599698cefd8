"""The method registry: every folder ``methods/<name>/`` that declares a :class:`MethodSpec`.

A method's package ``__init__.py`` sets ``SPEC = MethodSpec(...)``: its name, model class
(rebuilt from a saved folder by ``from_pretrained``), config dataclass, train entry and
command-line options. Everything that names a method reads this registry: :func:`equigrasp.load`,
``equigrasp train <method>``, ``sample --method``, the service's ``method`` field and the demo.
Adding a method is adding its folder; nothing central changes.

>>> from equigrasp.methods.registry import get_method, method_names
>>> method_names()                                   # ('coupled', 'evaluator', 'geodexgrasp', 'oracle')
>>> get_method("geodexgrasp").model.from_pretrained("runs/gdg/model")
"""

from __future__ import annotations

import argparse
import functools
import importlib
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from equigrasp.errors import UnknownNameError

KINDS = ("generator", "evaluator")


@dataclass(frozen=True)
class MethodSpec:
    """What a method folder registers.

    Attributes:
        name: the method's name, also the ``"method"`` of the ``config.json`` it saves.
        summary: one line for ``equigrasp train --help``.
        model: the model class: ``model(config)`` builds one, ``model.from_pretrained(folder)``
            rebuilds a saved one.
        config: the config dataclass (``from_dict`` / ``to_dict``), None when it has none.
        train: the ``equigrasp train <name>`` entry, ``train(data, out, config, train_config,
            options, log) -> (model, steps)``: ``data`` the dataset folders, ``options`` the
            values of the flags ``add_arguments`` declared (by their ``dest``), ``steps`` what
            the summary reports. None: not trainable.
        add_arguments: adds the method's own flags to its ``train`` parser.
        kind: ``"generator"`` (a :class:`~equigrasp.methods.base.GraspGenerator`) or
            ``"evaluator"`` (a grasp evaluator, loaded with :func:`equigrasp.pretrained.load_evaluator`).
        claims: ``claims(saved)`` is True for saved ``config.json`` documents of another
            method's name that this method loads (older files from before it had a folder).
        tiny: fields of a tiny config (seconds to train a few steps on a CPU): the registry's
            parametrised test trains, samples and round-trips every method with it.
    """

    name: str
    summary: str
    model: type
    config: type | None = None
    train: Callable[..., tuple[Any, Any]] | None = None
    add_arguments: Callable[[argparse.ArgumentParser], None] | None = None
    kind: str = "generator"
    claims: Callable[[dict], bool] | None = None
    tiny: dict | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"MethodSpec.kind must be one of {KINDS}, got {self.kind!r}")


@functools.cache
def methods() -> dict[str, MethodSpec]:
    """{name: spec} of every method folder, by name."""
    import equigrasp.methods as package

    found = {}
    for info in pkgutil.iter_modules(package.__path__):
        if info.ispkg:
            spec = getattr(importlib.import_module(f"{package.__name__}.{info.name}"), "SPEC", None)
            if isinstance(spec, MethodSpec):
                found[spec.name] = spec
    return dict(sorted(found.items()))


def method_names(kind: str | None = None, *, trainable: bool = False) -> tuple[str, ...]:
    """Registered method names (of one ``kind``; only those with a train entry when ``trainable``)."""
    return tuple(name for name, spec in methods().items()
                 if (kind is None or spec.kind == kind) and (not trainable or spec.train is not None))


def get_method(name: str) -> MethodSpec:
    """The spec of method ``name``; raises UnknownNameError listing the registered names."""
    found = methods()
    if name not in found:
        raise UnknownNameError(f"unknown method {name!r}; methods: {', '.join(found)}")
    return found[name]


def method_for(saved: dict) -> MethodSpec | None:
    """The method that loads a saved ``config.json`` document: one that claims it, else the
    method it names; None when no registered method does."""
    for spec in methods().values():
        if spec.claims is not None and spec.claims(saved):
            return spec
    return methods().get(saved.get("method"))
