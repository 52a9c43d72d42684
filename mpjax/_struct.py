"""The one way mpjax makes pytrees and static configs.

* :func:`pytree_dataclass` turns a class into a frozen dataclass registered with JAX as a
  pytree. Fields are children (traced, vmapped, differentiated) unless declared with
  :func:`static_field`, in which case they are part of the tree structure (hashed, compared,
  and a change triggers recompilation). Instances get ``.replace(**changes)``.
* :func:`config_dataclass` makes a frozen, hashable dataclass for static configuration
  (sizes, switches, option names) that is passed to jitted functions as a static argument.

Both are ``typing.dataclass_transform`` decorators, so type checkers (mypy, pyright) know the
decorated classes as frozen dataclasses: their fields, ``__init__`` and defaults. They do not
know the added ``.replace`` method; typed library code writes ``dataclasses.replace(s,
mean=...)``, which does the same and whose field names mypy checks.

Example::

    @pytree_dataclass
    class State:
        mean: jax.Array
        n_dims: int = static_field()

    s = State(mean=jnp.zeros(3), n_dims=3)
    s2 = dataclasses.replace(s, mean=s.mean + 1)  # or s.replace(mean=s.mean + 1)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, TypeVar, dataclass_transform, overload

import jax

T = TypeVar("T")

_STATIC = "mpjax_static"


def static_field(default: Any = dataclasses.MISSING, **kwargs: Any) -> Any:
    """A dataclass field that is static metadata of the pytree, not a traced child."""
    metadata = dict(kwargs.pop("metadata", {}) or {})
    metadata[_STATIC] = True
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=metadata, **kwargs)
    return dataclasses.field(default=default, metadata=metadata, **kwargs)


def _replace(self: Any, **changes: Any) -> Any:
    return dataclasses.replace(self, **changes)


# ``dataclass_transform`` tells type checkers that the decorated classes are frozen dataclasses
# (generated ``__init__``, fields, defaults through ``static_field``); the overloads give both
# spellings, ``@pytree_dataclass`` and ``@pytree_dataclass(eq=False)``, their types.
# (``frozen_default`` is a keyword of typing.dataclass_transform from Python 3.12; 3.11 accepts
# and records it through its ``**kwargs``.)
@overload
def pytree_dataclass(cls: type[T], /) -> type[T]: ...
@overload
def pytree_dataclass(cls: None = None, /, **dataclass_kwargs: Any) -> Callable[[type[T]], type[T]]: ...
@dataclass_transform(frozen_default=True, field_specifiers=(static_field, dataclasses.field))
def pytree_dataclass(cls: type[T] | None = None, /, **dataclass_kwargs: Any) -> type[T] | Callable[[type[T]], type[T]]:
    """Decorate ``cls`` as a frozen dataclass registered as a JAX pytree.

    Args:
      cls: the class to decorate.
      **dataclass_kwargs: forwarded to :func:`dataclasses.dataclass` (``frozen=True`` is
        always set).

    Returns:
      The decorated class, with a ``replace`` method.
    """

    def wrap(c: type[T]) -> type[T]:
        dc = dataclasses.dataclass(frozen=True, **dataclass_kwargs)(c)
        fields = dataclasses.fields(dc)  # type: ignore[arg-type]  # typeshed: fields() of a T that dataclass() made
        data = [f.name for f in fields if not f.metadata.get(_STATIC, False)]
        meta = [f.name for f in fields if f.metadata.get(_STATIC, False)]
        jax.tree_util.register_dataclass(dc, data_fields=data, meta_fields=meta)
        if "replace" not in dc.__dict__:
            dc.replace = _replace  # type: ignore[attr-defined]
        return dc

    return wrap if cls is None else wrap(cls)


@overload
def config_dataclass(cls: type[T], /) -> type[T]: ...
@overload
def config_dataclass(cls: None = None, /, **dataclass_kwargs: Any) -> Callable[[type[T]], type[T]]: ...
@dataclass_transform(frozen_default=True, field_specifiers=(static_field, dataclasses.field))
def config_dataclass(cls: type[T] | None = None, /, **dataclass_kwargs: Any) -> type[T] | Callable[[type[T]], type[T]]:
    """Decorate ``cls`` as a frozen, hashable dataclass for static configuration."""

    def wrap(c: type[T]) -> type[T]:
        dc = dataclasses.dataclass(frozen=True, **dataclass_kwargs)(c)
        if "replace" not in dc.__dict__:
            dc.replace = _replace  # type: ignore[attr-defined]
        return dc

    return wrap if cls is None else wrap(cls)


def field_names(obj_or_cls: Any) -> tuple[str, ...]:
    """Names of a dataclass' fields, in declaration order."""
    return tuple(f.name for f in dataclasses.fields(obj_or_cls))
