"""Controller memory as JSON: the checkers, and memories declared once as dataclass fields.

A memory is a dataclass whose fields are each declared with :func:`memory_field`: the value a
reset gives it, the converter that checks its JSON value on load, how it is written, and what a
memory saved before the field existed meant.  :func:`memory_dict`, :func:`read_memory`,
:func:`apply_memory` and :func:`reset_memory` read nothing but those declarations, so a field
added to a memory is saved, loaded and reset with no other change.

A converter is ``conv(value, where) -> value``: it returns the value in its Python form or raises
:class:`~hybridnav.errors.HybridnavError` as ``controller memory <where> must be <what is
allowed>, got <value>`` (built on :mod:`hybridnav.checks`).  A state file is user input.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable
from typing import Any

from hybridnav import checks
from hybridnav.errors import HybridnavError

Conv = Callable[[Any, str], Any]
#: a pass ``[x0, y0, x1, y1]`` (the same as :data:`hybridnav.agents.coverage.Segment`)
Segment = list[int]


# ----- converters: one JSON value, checked ----------------------------------------------------------
def _name(where: str) -> str:
    return f"controller memory {where}"


def _bad(where: str, want: str, got: Any) -> HybridnavError:
    return HybridnavError(f"{_name(where)} must be {want}, got {got!r:.60}")


def as_int(lo: int | None = None, hi: int | None = None) -> Conv:
    """An integer in [lo, hi] (a missing bound is unbounded)."""
    def conv(v: Any, where: str) -> int:
        return checks.integer(_name(where), v, lo, hi)
    return conv


def as_float(lo: float = -math.inf, hi: float = math.inf, *, none_is: float | None = None) -> Conv:
    """A finite number in [lo, hi]; ``null`` stands for ``none_is`` where one is given (JSON has no inf)."""
    def conv(v: Any, where: str) -> float:
        if v is None and none_is is not None:
            return none_is
        return checks.number(_name(where), v, None if math.isinf(lo) else lo, None if math.isinf(hi) else hi)
    return conv


def as_choice(*allowed: Any) -> Conv:
    """One of ``allowed``; ``true`` is not ``1`` unless a bool is allowed."""
    def conv(v: Any, where: str) -> Any:
        if isinstance(v, bool) and not any(isinstance(a, bool) for a in allowed):
            raise _bad(where, "one of " + ", ".join(repr(a) for a in allowed), v)
        return checks.choice(_name(where), v, allowed)
    return conv


def as_bool(v: Any, where: str) -> bool:
    """true or false."""
    return checks.boolean(_name(where), v)


def as_point(optional: bool = True) -> Conv:
    """A point: a list of 2 or 3 finite numbers (or null when optional)."""
    num = as_float()

    def conv(v: Any, where: str) -> list[float] | None:
        if v is None and optional:
            return None
        if not isinstance(v, list) or not 2 <= len(v) <= 3:
            raise _bad(where, "a list of 2 or 3 numbers" + (" or null" if optional else ""), v)
        return [num(x, where) for x in v]
    return conv


def as_list(item: Conv, max_len: int = 100_000) -> Conv:
    """A list of at most ``max_len`` items, each checked by ``item`` (named ``where[i]``)."""
    def conv(v: Any, where: str) -> list[Any]:
        if not isinstance(v, list) or len(v) > max_len:
            raise _bad(where, f"a list of at most {max_len} items", v)
        return [item(x, f"{where}[{i}]") for i, x in enumerate(v)]
    return conv


def as_optional(conv: Conv) -> Conv:
    """null, or a value ``conv`` accepts."""
    def opt(v: Any, where: str) -> Any:
        return None if v is None else conv(v, where)
    return opt


def as_segment(v: Any, where: str) -> Segment:
    """A pass ``[x0, y0, x1, y1]`` of integers, along x or along y."""
    if not isinstance(v, list | tuple) or len(v) != 4:
        raise _bad(where, "a pass [x0, y0, x1, y1]", v)
    seg = [as_int(-1_000_000, 1_000_000)(c, f"{where}[{i}]") for i, c in enumerate(v)]
    if seg[0] != seg[2] and seg[1] != seg[3]:
        raise _bad(where, "a pass along x or along y (x0 == x1 or y0 == y1)", v)
    return seg


def as_object_or_none(v: Any, where: str) -> dict[str, Any] | None:
    """A JSON object or null, kept as it is (checked in full by whoever rebuilds it)."""
    if v is not None and not isinstance(v, dict):
        raise HybridnavError(f"{_name(where)} must be a JSON object or null")
    return v


def as_any(v: Any, where: str) -> Any:
    """Anything: checked in full later, by whoever reads it."""
    return v


def load_fields(name: str, d: Any, spec: dict[str, Conv]) -> dict[str, Any]:
    """Check a memory dict against ``spec`` (field -> converter): every field, nothing else."""
    if not isinstance(d, dict):
        raise HybridnavError(f"{_name(name)} must be a JSON object, got {type(d).__name__}")
    missing = sorted(set(spec) - set(d))
    unknown = sorted(set(d) - set(spec))
    if missing or unknown:
        raise HybridnavError(f"{_name(name)}: " + "; ".join(
            ([f"missing {', '.join(missing)}"] if missing else []) + ([f"unknown {', '.join(unknown)}"] if unknown
                                                                       else [])))
    return {k: conv(d[k], f"{name}.{k}") for k, conv in spec.items()}


# ----- memories declared once -------------------------------------------------------------------------
#: ``missing`` of a field every saved memory has
REQUIRED: Any = object()


@dataclasses.dataclass(frozen=True)
class FieldSpec:
    """How one memory field travels through JSON (the metadata :func:`memory_field` attaches)."""

    #: the JSON value -> the field's value (checked)
    check: Conv
    #: the field's value -> its JSON value
    save: Callable[[Any], Any]
    #: the JSON value assumed when a memory saved before this field existed lacks it (REQUIRED: none)
    missing: Any = REQUIRED
    #: for an object that needs the world to be rebuilt (the posterior's and the flee planner's
    #: pictures): the attribute that holds its checked JSON after a load, while the field itself is
    #: None until the next decision rebuilds the object from it
    deferred_to: str | None = None
    #: a value not written at all (an optional part of a memory that older memories lack: the wind's
    #: estimate, absent from a mission without wind); ``missing`` is what reading it back gives
    omit: Any = REQUIRED


def _json_copy(v: Any) -> Any:
    return copy.deepcopy(v)


def memory_field(default: Any = dataclasses.MISSING, *, factory: Callable[[], Any] | None = None, check: Conv,
                 save: Callable[[Any], Any] = _json_copy, missing: Any = REQUIRED,
                 deferred_to: str | None = None, omit: Any = REQUIRED) -> Any:
    """A dataclass field of a memory: its reset value (``default``, or ``factory()`` for a mutable
    one), its load ``check``, its ``save`` (a copy of the plain JSON value unless given), the value
    an older memory without it meant (``missing``), ``deferred_to`` and ``omit`` (see :class:`FieldSpec`)."""
    meta = {"memory": FieldSpec(check, save, missing, deferred_to, omit)}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _specs(memory: Any) -> list[tuple[dataclasses.Field[Any], FieldSpec]]:
    return [(f, f.metadata["memory"]) for f in dataclasses.fields(memory) if "memory" in f.metadata]


def memory_dict(memory: Any) -> dict[str, Any]:
    """Every memory field's JSON value, in declaration order."""
    out: dict[str, Any] = {}
    for f, spec in _specs(memory):
        v = getattr(memory, f.name)
        if spec.omit is not REQUIRED and v is spec.omit:
            continue
        out[f.name] = getattr(memory, spec.deferred_to) if spec.deferred_to and v is None else spec.save(v)
    return out


def read_memory(memory: Any, d: Any, name: str, extra: dict[str, Conv] | None = None) -> dict[str, Any]:
    """Check the JSON memory ``d`` of the memory class (or instance) ``memory``: every field, nothing
    else, the fields of older memories filled in; ``extra`` checks keys that are not fields (the
    controller's ``kind``).  Returns the checked values by field name."""
    if isinstance(d, dict):
        d = dict(d)
        for f, spec in _specs(memory):
            if spec.missing is not REQUIRED:
                d.setdefault(f.name, spec.missing)
    return load_fields(name, d, {**(extra or {}), **{f.name: spec.check for f, spec in _specs(memory)}})


def apply_memory(memory: Any, values: dict[str, Any]) -> None:
    """Set every memory field from :func:`read_memory`'s values (a deferred one: its JSON held aside)."""
    for f, spec in _specs(memory):
        if spec.deferred_to:
            setattr(memory, f.name, None)
            setattr(memory, spec.deferred_to, values[f.name])
        else:
            setattr(memory, f.name, values[f.name])


def nested(cls: Any) -> dict[str, Any]:
    """:func:`memory_field` arguments for a field that is itself a memory with ``to_dict`` /
    ``from_dict`` (a rule's: :class:`~hybridnav.agents.rules.Avoider`, ...), reset to ``cls()``."""
    return {"factory": cls, "check": lambda v, where: cls.from_dict(v), "save": cls.to_dict}


def reset_memory(memory: Any, **fresh: Any) -> None:
    """Every memory field back to its declared reset value, or to ``fresh[name]`` where given (a value
    that depends on the controller's parameters)."""
    unknown = set(fresh) - {f.name for f, _ in _specs(memory)}
    if unknown:
        raise TypeError(f"not memory fields: {', '.join(sorted(unknown))}")
    for f, spec in _specs(memory):
        if f.name in fresh:
            v = fresh[f.name]
        elif f.default_factory is not dataclasses.MISSING:
            v = f.default_factory()
        else:
            v = f.default
        setattr(memory, f.name, v)
        if spec.deferred_to:
            setattr(memory, spec.deferred_to, None)


class ControllerMemory:
    """``state_dict`` / ``load_state_dict`` of a controller whose memory is a dataclass of
    :func:`memory_field` s (the controller subclasses it): ``{"kind": kind, field: JSON, ...}``."""

    kind: str

    def state_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, **memory_dict(self)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Refuses (HybridnavError) anything :meth:`state_dict` cannot have written; changes nothing then."""
        if not isinstance(state, dict) or state.get("kind") != self.kind:
            got = state.get("kind") if isinstance(state, dict) else type(state).__name__
            raise HybridnavError(f"controller state is for {got!r}, expected a {self.kind!r} controller's state")
        values = read_memory(self, state, self.kind, {"kind": as_choice(self.kind)})
        self.check_memory(values)
        apply_memory(self, values)

    def check_memory(self, values: dict[str, Any]) -> None:
        """Checks that span fields, on :func:`read_memory`'s values (raise HybridnavError); none here."""
