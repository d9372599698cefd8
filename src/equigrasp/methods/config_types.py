"""The types of a config document (a saved ``config.json``'s ``"config"``, a ``--config`` file)
checked against its config dataclass's annotations before the config is built.

    check_config_types(GeoDexGraspConfig, saved["config"], "model/config.json: config")

A config's ``__post_init__`` checks its values (ranges, names); this checks what comes first, that
each value has its field's type (``weight_rotation: "x"`` is not a float, ``ipdf: 5`` is not an
object), so a bad file gives an error naming the field instead of a ``TypeError`` from inside the
config. Nested config dataclasses (``encoder``) are checked the same way, their unknown keys
refused; the top level's unknown keys are left to the config's ``from_dict`` (which knows its
legacy keys). Annotations it does not know are not checked.
"""

from __future__ import annotations

import dataclasses
import types
import typing

from equigrasp.errors import InvalidInputError, require

_SCALARS = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


def check_config_types(config: type, data: object, where: str, *, nested: bool = False) -> None:
    """A clear :class:`InvalidInputError` naming ``where.field`` unless every field of ``data`` (a
    JSON object) has the type the dataclass ``config`` annotates; ``nested`` also refuses keys
    that are not fields."""
    require(isinstance(data, dict), f"{where} must be a JSON object of {config.__name__} fields, "
                                    f"got {type(data).__name__} {data!r}")
    try:
        hints = typing.get_type_hints(config)
    except Exception:  # noqa: BLE001 - annotations that do not resolve at run time are not checked
        return
    fields = {f.name for f in dataclasses.fields(config) if f.init}
    unknown = sorted(set(data) - fields)
    require(not (nested and unknown), f"{where}: unknown {config.__name__} fields {unknown}; known: {sorted(fields)}")
    for name in fields & set(data):
        _check_value(hints.get(name), data[name], f"{where}.{name}")


def _check_value(hint: object, value: object, where: str) -> None:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return
        options = [a for a in args if a is not type(None)]
        if len(options) == 1:
            _check_value(options[0], value, where)
        return
    if dataclasses.is_dataclass(hint):
        check_config_types(hint, value, where, nested=True)
    elif hint in _SCALARS:
        fits = isinstance(value, bool) if hint is bool else (
            isinstance(value, (int, float) if hint is float else hint) and not isinstance(value, bool))
        if not fits:
            raise InvalidInputError(f"{where} must be {_SCALARS[hint]}, got {value!r}")
    elif hint is dict or origin is dict:
        require(isinstance(value, dict), f"{where} must be a JSON object, got {value!r}")
    elif origin in (tuple, list):
        require(isinstance(value, (list, tuple)), f"{where} must be a list, got {value!r}")
