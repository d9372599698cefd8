"""Load a grasp method by name (a model shipped with equigrasp) or from a saved folder.

>>> import equigrasp as eg
>>> model = eg.load("geodexgrasp-shadow")        # shipped with the package
>>> model = eg.load("runs/gdg/model")            # a folder written by save_pretrained

A saved folder's ``config.json`` names its method; the method registry
(:mod:`equigrasp.methods.registry`) gives the class whose ``from_pretrained`` rebuilds it. Shipped
models live in ``equigrasp/pretrained_models/<name>/``; the defaults the CLI, the service and the
demo use are :data:`DEFAULT_METHOD`, :data:`DEFAULT_HAND` and :data:`DEFAULT_MODEL`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from equigrasp.errors import InvalidInputError, UnknownNameError
from equigrasp.methods.base import CONFIG_FILE

SHIPPED_DIR = Path(__file__).parent / "pretrained_models"
DEFAULT_METHOD = "geodexgrasp"
DEFAULT_HAND = "shadow"
DEFAULT_MODEL = f"{DEFAULT_METHOD}-{DEFAULT_HAND}"


def shipped_models() -> tuple[str, ...]:
    """Names of the grasp generators shipped in this installation (evaluators: :func:`shipped_evaluators`)."""
    return tuple(name for name, method in _shipped().items() if method != _evaluator_method())


def default_model(method: str | None = None, hand: str | None = None) -> str:
    """The shipped model of ``method`` for ``hand`` (``<method>-<hand>``; defaults
    :data:`DEFAULT_METHOD`, :data:`DEFAULT_HAND`), or a clear error."""
    method, hand = method or DEFAULT_METHOD, hand or DEFAULT_HAND
    name = f"{method}-{hand}"
    shipped = shipped_models()
    if name not in shipped:
        raise UnknownNameError(f"no shipped {method} model for hand {hand!r} (shipped: {', '.join(shipped) or 'none'}); "
                               f"train one (equigrasp train {method} ...) and pass --model DIR")
    return name


def shipped_evaluators() -> tuple[str, ...]:
    """Names of the grasp evaluators shipped in this installation (``evaluator-<hand>``)."""
    return tuple(name for name, method in _shipped().items() if method == _evaluator_method())


def _evaluator_method() -> str:
    from equigrasp.models.evaluator import METHOD

    return METHOD


def _shipped() -> dict[str, object]:
    """{shipped folder name: the method its config names}."""
    if not SHIPPED_DIR.is_dir():
        return {}
    found = {}
    for folder in sorted(SHIPPED_DIR.iterdir()):
        if (folder / CONFIG_FILE).is_file():
            try:
                found[folder.name] = json.loads((folder / CONFIG_FILE).read_text()).get("method")
            except (ValueError, AttributeError):
                found[folder.name] = None
    return found


def load(name_or_path: str | os.PathLike):
    """A :class:`~equigrasp.methods.base.GraspGenerator` from a shipped model name or a saved folder."""
    path, spec = _method_of(name_or_path)
    if spec.kind == "evaluator":
        raise InvalidInputError(f"{path} is a grasp evaluator, not a grasp generator; load it with "
                                "equigrasp.load_evaluator (CLI: sample --rank evaluator --evaluator PATH)")
    return _from_pretrained(spec, path)


def load_evaluator(name_or_path: str | os.PathLike):
    """A :class:`~equigrasp.models.evaluator.GraspEvaluator` from a shipped name (``evaluator-shadow``)
    or a saved folder."""
    path, spec = _method_of(name_or_path)
    if spec.kind != "evaluator":
        raise InvalidInputError(f"{path} holds a {spec.name!r} model, not a grasp evaluator")
    return _from_pretrained(spec, path)


def _from_pretrained(spec, path: Path):
    """``spec``'s model rebuilt from ``path``, its config's field types checked first
    (:func:`~equigrasp.methods.config_types.check_config_types`); a value that still does not fit
    the config (a sub-config's unknown key) is an InvalidInputError naming the file, not a traceback."""
    from equigrasp.methods.config_types import check_config_types

    config = path / CONFIG_FILE
    saved = json.loads(config.read_text())  # _resolve read it already: it is a JSON object
    if spec.config is not None and isinstance(saved.get("config"), dict):
        check_config_types(spec.config, saved["config"], f"{config}: config")
    try:
        return spec.model.from_pretrained(path)
    except (TypeError, AttributeError, KeyError) as exc:
        raise InvalidInputError(f"{config}: a value does not fit the {spec.name} config ({exc}); "
                                "compare the file with one equigrasp saved") from None


def _method_of(name_or_path: str | os.PathLike):
    """(folder, the registered method that loads it) of a shipped name or a saved folder."""
    from equigrasp.methods.registry import method_for, method_names

    path, config, saved = _resolve(name_or_path)
    spec = method_for(saved)
    if spec is None:
        raise UnknownNameError(f"{config} is for method {saved.get('method')!r}; known methods: "
                               f"{', '.join(method_names())}")
    return path, spec


def shipped_evaluator(hand: str) -> str | None:
    """The name of the evaluator shipped for ``hand`` (``evaluator-<hand>``), or None."""
    name = f"evaluator-{hand}"
    return name if name in shipped_evaluators() else None


def _resolve(name_or_path: str | os.PathLike) -> tuple[Path, Path, dict]:
    """(folder, its config.json, the document it holds) of a shipped name or a saved folder."""
    path = Path(name_or_path)
    if not path.is_dir():
        shipped = tuple(_shipped())
        if str(name_or_path) not in shipped:
            raise UnknownNameError(f"no model {str(name_or_path)!r}: not a folder, and not a shipped model "
                                   f"(shipped: {', '.join(shipped) or 'none in this version'}); give the folder "
                                   "a model was saved to with save_pretrained")
        path = SHIPPED_DIR / str(name_or_path)
    config = path / CONFIG_FILE
    if not config.is_file():
        raise InvalidInputError(f"{path} has no {CONFIG_FILE}; it is not a saved model folder")
    try:
        saved = json.loads(config.read_text())
        saved.get("method")
    except (json.JSONDecodeError, AttributeError, UnicodeDecodeError) as exc:
        raise InvalidInputError(f"{config} is not a valid model config ({exc})") from None
    return path, config, saved
