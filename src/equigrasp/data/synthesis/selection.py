"""Which objects a dataset build makes: the object spec, scaled instances, the hand's range.

:func:`build_objects` turns ``equigrasp synth``'s ``--objects`` spec and ``--scales`` into the
instance ids to build: every selected object and, after it, its base object at each scale
(``<base>@<scale>``, :func:`~equigrasp.objects.split_scale`), less those outside the hand's
graspable range (:class:`~equigrasp.hands.spec.GraspableExtent`, base objects included), with a
record of what was left out and why.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict

from equigrasp.data.shards import shard_stem
from equigrasp.errors import InvalidInputError, UnknownNameError
from equigrasp.objects.sets import OBJECT_SETS, object_extents, object_set, scaled_object_id, split_scale


def build_objects(hand_name: str, spec: str | Sequence[str], scales: Sequence[float] = ()) -> tuple[
        list[str], list[float], dict]:
    """``(ids, scales, out_of_range)``: the instance ids to build (:func:`select_objects`, then
    :func:`with_scales`, then :func:`graspable_split`), the checked scales, and what the range
    left out (``range_m``, ``count``, ``reasons``: rule -> count, ``objects``: id -> reason).

    Raises InvalidInputError for a bad spec or scale, or when nothing is in range;
    UnknownNameError for unknown objects or sets.
    """
    checked = list(check_scales(scales))
    selected = with_scales(select_objects(spec), checked)
    check_ids(selected)
    ids, dropped = graspable_split(hand_name, selected)
    if not ids:
        raise InvalidInputError(f"none of the {len(selected)} selected objects is in the graspable range of "
                                f"{hand_name} ({next(iter(dropped.values()))}, ...)")
    return ids, checked, _out_of_range(hand_name, dropped)


def select_objects(spec: str | Sequence[str]) -> list[str]:
    """Object ids from a spec: comma-separated items, each a set name (``household``: all of it),
    ``SET:N`` (N of the set, evenly spaced through its sorted keys, so the choice is stable) or
    an object id. Duplicates are dropped, order kept."""
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    out: list[str] = []
    for item in (i.strip() for i in items):
        if not item:
            continue
        name, _, count = item.partition(":")
        if name in OBJECT_SETS:
            ids = sorted(object_set(name))
            if count:
                if not count.isdigit() or int(count) < 1:
                    raise InvalidInputError(f"object spec {item!r}: after ':' give a count >= 1, e.g. {name}:20")
                n = min(int(count), len(ids))
                ids = [ids[(k * len(ids)) // n] for k in range(n)]
            out += ids
        elif "/" in item:
            out.append(item)
        else:
            raise InvalidInputError(f"object spec {item!r} is neither a set ({', '.join(OBJECT_SETS)}), "
                                    "SET:N, nor an object id like primitives/sphere_r040")
    if not out:
        raise InvalidInputError(f"object spec {spec!r} selects no objects")
    return list(dict.fromkeys(out))


def with_scales(ids: Sequence[str], scales: Sequence[float]) -> list[str]:
    """``ids`` and, after each, its base object at every scale of ``scales`` (ids ``<base>@<scale>``,
    duplicates dropped, order kept). Scales are checked: in [0.25, 4], not 1, each once."""
    checked = check_scales(scales)
    out = []
    for object_id in ids:
        base = split_scale(object_id)[0]
        out += [object_id] + [scaled_object_id(base, scale) for scale in checked]
    return list(dict.fromkeys(out))


def check_scales(scales: Sequence[float]) -> tuple[float, ...]:
    """``scales`` as floats rounded to 2 decimals, each in [0.25, 4], not 1 and given once."""
    try:
        values = tuple(round(float(s), 2) for s in scales)
    except (TypeError, ValueError):
        raise InvalidInputError(f"scales must be numbers like 0.80,1.25, got {scales!r}") from None
    for value in values:
        scaled_object_id("primitives/sphere_r040", value)  # checks the range
    if 1.0 in values or len(set(values)) != len(values):
        raise InvalidInputError(f"scales {list(values)} must each be given once and not be 1.00 "
                                "(every selected object is built at its own scale anyway)")
    return values


def graspable_split(hand_name: str, ids: Sequence[str]) -> tuple[list[str], dict[str, str]]:
    """``ids`` the hand's :class:`~equigrasp.hands.spec.GraspableExtent` admits (order kept), and
    the others with the reason (``"longest extent < 40 mm (32 mm)"``). All ids pass for a hand
    without a range."""
    from equigrasp.hands import get_spec

    extent = get_spec(hand_name).graspable_extent
    if extent is None:
        return list(ids), {}
    dropped = {i: why for i in ids if (why := extent.why_not(object_extents(i))) is not None}
    return [i for i in ids if i not in dropped], dropped


def check_ids(ids: list[str]) -> None:
    """Built-in ids must exist; two ids must not share a shard file name."""
    for object_id in ids:
        set_name, _, key = split_scale(object_id)[0].partition("/")
        if set_name in OBJECT_SETS and key not in OBJECT_SETS[set_name].keys:
            raise UnknownNameError(f"no object {object_id!r} in set {set_name!r}; "
                                   f"see `equigrasp objects --set {set_name}`")
        if set_name not in OBJECT_SETS:
            raise UnknownNameError(f"object {object_id!r}: unknown set {set_name!r}; sets: {', '.join(OBJECT_SETS)}")
    stems: dict[str, str] = {}
    for object_id in ids:
        other = stems.setdefault(shard_stem(object_id).lower(), object_id)
        if other != object_id:
            raise InvalidInputError(f"objects {other!r} and {object_id!r} would share one shard file")


def _out_of_range(hand_name: str, dropped: dict[str, str]) -> dict:
    """What the graspable range left out: the range, counts per rule and the reason per object."""
    from equigrasp.hands import get_spec

    extent = get_spec(hand_name).graspable_extent
    reasons = Counter(why.partition(" (")[0] for why in dropped.values())
    return {"range_m": None if extent is None else asdict(extent), "count": len(dropped),
            "reasons": dict(sorted(reasons.items())), "objects": dict(sorted(dropped.items()))}
