"""Read-only copies of shared test data: a module-scoped episode result that one test could
change would change what the next test sees (and make the suite depend on test order)."""

from __future__ import annotations

import dataclasses
from types import MappingProxyType
from typing import Any

import numpy as np


def _frozen(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        out = value.copy()
        out.setflags(write=False)
        return out
    if isinstance(value, dict):
        return MappingProxyType({k: _frozen(v) for k, v in value.items()})
    if isinstance(value, (list, tuple)):
        return tuple(_frozen(v) for v in value)
    return value


def frozen_episode(record: dict[str, Any], trace: Any) -> tuple[Any, Any]:
    """The record as a read-only mapping and the trace with tuples and read-only arrays."""
    trace = dataclasses.replace(
        trace, **{f.name: _frozen(getattr(trace, f.name)) for f in dataclasses.fields(trace)})
    return _frozen(record), trace


def thawed(value: Any) -> Any:
    """A comparable plain copy: mappings as dicts and sequences as lists (a frozen record's
    tuples equal the fresh record's lists)."""
    if isinstance(value, (dict, MappingProxyType)):
        return {k: thawed(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [thawed(v) for v in value]
    return value
