"""Record: the base of zraster's immutable value types (Camera, Light, Stats, ...).

It gives what ``dataclass(frozen=True)`` would: keyword or positional construction with
defaults, repr, == and hash over the fields, no assignment, pickling. Not dataclasses: on
Python 3.11 each one compiles its ~6 generated methods at import, ~0.5 ms a class, which
was 5 of the 14 ms of a cold first render (``python -X importtime``).

A subclass names its fields in ``__slots__`` and takes them in ``__init__``, which ends
with ``self._init(locals())``. Identity types (holding numpy arrays) set
``__eq__ = object.__eq__`` and ``__hash__ = object.__hash__``.
"""

from __future__ import annotations


class Record:
    __slots__ = ()
    _fields: tuple = ()  # (name, its slot's setter), per class

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        # The slots' own setters: a third faster than object.__setattr__, which looks each up
        cls._fields = tuple((name, getattr(cls, name).__set__) for name in cls.__slots__)

    def _init(self, values: dict) -> None:
        for name, set_field in self._fields:
            set_field(self, values[name])

    def _values(self) -> tuple:
        return tuple(getattr(self, name) for name in self.__slots__)

    def as_dict(self) -> dict:
        """The fields by name, in order."""
        return {name: getattr(self, name) for name in self.__slots__}

    def __setattr__(self, name: str, value) -> None:
        raise AttributeError(f"{type(self).__name__} is immutable: cannot assign to {name}")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"{type(self).__name__} is immutable: cannot delete {name}")

    def __repr__(self) -> str:
        fields = ", ".join(f"{name}={getattr(self, name)!r}" for name in self.__slots__)
        return f"{type(self).__name__}({fields})"

    def __eq__(self, other) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return self._values() == other._values()

    def __hash__(self) -> int:
        return hash(self._values())

    def __reduce__(self):
        return _rebuild, (type(self), self.as_dict())


def _rebuild(cls, fields: dict):
    return cls(**fields)
