"""Command-line flags built from a config dataclass, so that a flag's default is the field's.

    add_config_arguments(parser, TrainConfig, help=TRAIN_HELP, skip=("steps",))
    TrainConfig(**config_values(args, TrainConfig))

A field ``grad_clip_value`` becomes ``--grad-clip-value`` (``aliases`` adds older names); its
type is read from the annotation (int, float, str, bool or ``X | None``) and its default from the
dataclass, and the help text ends with the default.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing

_TYPES = {"int": int, "float": float, "str": str}


def _parse_type(annotation: str):
    """The value type of a field annotation written as a string (``from __future__ import annotations``)."""
    names = [part.strip() for part in annotation.split("|") if part.strip() != "None"]
    if len(names) != 1 or names[0] not in (*_TYPES, "bool"):
        raise TypeError(f"no command-line type for the annotation {annotation!r}")
    return bool if names[0] == "bool" else _TYPES[names[0]]


def add_config_arguments(parser: argparse.ArgumentParser | argparse._ArgumentGroup, config: type, *,
                         help: dict[str, str], skip: tuple[str, ...] = (),
                         aliases: dict[str, tuple[str, ...]] | None = None) -> None:
    """One flag per field of the dataclass ``config`` that ``help`` describes (others and ``skip``
    are left out); ``dest`` is the field's name."""
    hints = {f.name: f.type if isinstance(f.type, str) else typing.get_type_hints(config)[f.name].__name__
             for f in dataclasses.fields(config)}
    for field in dataclasses.fields(config):
        if field.name in skip or field.name not in help:
            continue
        kind = _parse_type(hints[field.name])
        flags = [f"--{field.name.replace('_', '-')}", *(aliases or {}).get(field.name, ())]
        if kind is bool:
            parser.add_argument(*flags, dest=field.name, action=argparse.BooleanOptionalAction,
                                default=field.default, help=f"{help[field.name]} ({field.default})")
        else:
            parser.add_argument(*flags, dest=field.name, type=kind, default=field.default,
                                help=f"{help[field.name]} ({field.default})")


def config_values(args: argparse.Namespace, config: type) -> dict:
    """The fields of ``config`` that ``args`` holds, by name."""
    return {f.name: getattr(args, f.name) for f in dataclasses.fields(config) if hasattr(args, f.name)}
