"""Typed, validated configuration: one loader for every YAML file ieap-rt reads.

A config schema is a frozen dataclass whose fields are declared with :func:`param`. :func:`parse`
turns a mapping (from ``yaml.safe_load``) into an instance, checking every value at load: missing
keys, unknown keys (typos, with a suggestion), wrong types, NaN/inf, bounds, choices, and nested
sections. Every failure raises :class:`~ieap_rt.errors.ConfigError` with one line naming the file,
the key path and what was expected::

    configs/x.yaml: controller.hinf.we.m: must be > 1, got 0.5

Supported field types: ``float``, ``int``, ``bool``, ``str``, ``Literal[...]``, ``X | None``,
``tuple[X, ...]`` and fixed ``tuple[X, Y]``, nested dataclasses, and ``dict`` (a raw mapping handed to
a plugin that validates it with its own schema through :func:`parse`).

A schema may define ``validate(self)`` for checks across fields; it raises :class:`FieldError` with
the key it blames, and the loader adds the file and the section's path. A section whose schema
depends on its own content (``controller``: ``type`` picks the kind whose schema reads the rest)
defines the classmethod ``from_config(data, *, source, path)`` and its inverse ``to_data(self)``.
A ``validate`` that refuses keys with no effect asks :func:`written` whether a key was in the file
(a key written at its default value has no effect either, and is refused alike).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import stat
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin

import yaml

from .errors import ConfigError

__all__ = ["param", "parse", "read_yaml", "load", "FieldError", "to_dict", "dump_yaml", "written", "keep_written",
           "unknown_key", "parse_fields", "close_match"]

T = TypeVar("T")
_MISSING = dataclasses.MISSING
INT_MAX = 2**63 - 1  # integers are stored as int64 (run files, numpy)
MAX_STR = 10_000  # a config string longer than this is not a name, a path or a description


class FieldError(Exception):
    """Raised by a schema's ``validate`` to blame one key (relative to the schema's section)."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key}: {message}")
        self.key = key
        self.message = message


#: the instance attribute :func:`parse` records the keys of its mapping in (not a field)
_WRITTEN = "_written_keys"


def written(obj: Any, name: str) -> bool:
    """Whether the field ``name`` of a parsed section was written in its file, or differs from its
    default (a section built in code: no record of its mapping)."""
    if name in obj.__dict__.get(_WRITTEN, ()):
        return True
    f = next(f for f in dataclasses.fields(obj) if f.name == name)
    default = f.default if f.default_factory is _MISSING else f.default_factory()
    return bool(getattr(obj, name) != default)


def keep_written(new: T, old: Any) -> T:
    """``new`` (a ``dataclasses.replace`` of ``old``) with the record of the keys ``old`` was written with."""
    keys = old.__dict__.get(_WRITTEN)
    if keys is not None:
        object.__setattr__(new, _WRITTEN, keys)
    return new


def param(
    default: Any = _MISSING,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    nonzero: bool = False,
    unit: str = "",
    doc: str = "",
    default_factory: Any = _MISSING,
) -> Any:
    """Declare a config field with its bounds, unit and description.

    Parameters
    ----------
    default, default_factory
        As for :func:`dataclasses.field`; without either the key is required.
    gt, ge, lt, le
        Bounds on a number (or on each number of a tuple).
    nonzero
        The number must not be 0 (a signed physical constant).
    unit, doc
        Shown in error messages and in generated docs.
    """
    meta = {"gt": gt, "ge": ge, "lt": lt, "le": le, "nonzero": nonzero, "unit": unit, "doc": doc}
    if default_factory is not _MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


# --------------------------------------------------------------------------------------------------
# YAML reading


class _Loader(yaml.SafeLoader):
    """SafeLoader that reads ``1e-6`` as a float (YAML 1.1 wants ``1.0e-6``) and refuses duplicate keys."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: dict[Any, Any] = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            hash(key)
        except TypeError:  # a list or mapping used as a key: a YAML error, not an internal one
            raise yaml.constructor.ConstructorError(
                None, None, "a key must be a plain value, found a list or mapping", key_node.start_mark
            ) from None
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
        seen[key] = loader.construct_object(value_node, deep=deep)
    return seen


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


#: The largest config file read (bytes): a config is a page of text, and /dev/zero is not one.
MAX_CONFIG_BYTES = 1 << 20
#: The most values a YAML document may expand to through its aliases (an alias bomb expands to billions).
MAX_YAML_NODES = 100_000


def _kind_of(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def read_text_bounded(path: str | Path, what: str = "YAML file", limit: int = MAX_CONFIG_BYTES) -> str:
    """The UTF-8 text of a regular file of at most ``limit`` bytes; anything else is a one-line
    ConfigError (a FIFO is not waited on, a device not read, a huge file not loaded)."""
    p = Path(path)
    if "\0" in str(p):
        raise ConfigError(f"{str(p)!r}: the path contains a NUL byte")
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a directory, expected a {what}") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(f"{p}: is {_kind_of(st.st_mode)}, expected a {what}")
        if st.st_size > limit:
            raise ConfigError(f"{p}: {st.st_size} bytes is too large for a {what} (at most {limit})")
        chunks, total = [], 0
        while total <= limit:
            chunk = os.read(fd, min(65536, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        if total > limit:
            raise ConfigError(f"{p}: more than {limit} bytes is too large for a {what}")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    raw = b"".join(chunks)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not a text file (byte {exc.start} is not UTF-8), expected a {what}") from None


def _expanded_size(root: yaml.Node) -> int:
    """How many nodes the document has with every alias expanded (memoized; a cycle is an error)."""
    sizes: dict[int, int] = {}
    active: set[int] = set()

    def size(node: yaml.Node) -> int:
        key = id(node)
        if key in sizes:
            return sizes[key]
        if key in active:
            raise yaml.constructor.ConstructorError(None, None, "a recursive alias (a value that contains itself)",
                                                    node.start_mark)
        active.add(key)
        if isinstance(node, yaml.SequenceNode):
            n = 1 + sum(size(c) for c in node.value)
        elif isinstance(node, yaml.MappingNode):
            n = 1 + sum(size(k) + size(v) for k, v in node.value)
        else:
            n = 1
        active.discard(key)
        sizes[key] = n = min(n, MAX_YAML_NODES + 1)
        return n

    return size(root)


def _load_yaml(text: str) -> Any:
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        n = _expanded_size(node)
        if n > MAX_YAML_NODES:
            raise yaml.constructor.ConstructorError(
                None, None, f"its aliases expand to more than {MAX_YAML_NODES} values (an alias bomb?)", node.start_mark
            )
        return loader.construct_document(node)
    finally:
        loader.dispose()


def read_yaml(path: str | Path) -> dict:
    """Read a YAML file that must hold a mapping; every failure is a one-line ConfigError."""
    p = Path(path)
    text = read_text_bounded(p)
    try:
        data = _load_yaml(text)  # _Loader derives from SafeLoader
    except RecursionError:
        raise ConfigError(f"{p}: not valid YAML: nested too deeply") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise ConfigError(f"{p}: not valid YAML: {str(exc).splitlines()[0]}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{p}: not valid YAML{where}: {problem}") from None
    if data is None:
        raise ConfigError(f"{p}: file is empty, expected a YAML mapping")
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: expected a YAML mapping of keys, got {type(data).__name__}")
    return data


# --------------------------------------------------------------------------------------------------
# parsing


def _describe(tp: Any) -> str:
    origin = get_origin(tp)
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    if origin in (typing.Union, types.UnionType):
        parts = [_describe(a) for a in get_args(tp) if a is not type(None)]
        return " or ".join(parts) + " or null"
    if origin is tuple:
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_describe(args[0]).removeprefix('a ').removeprefix('an ')}s"
        return f"a list of {len(args)} values"
    if dataclasses.is_dataclass(tp):
        return "a mapping (section)"
    if tp is dict or origin is dict:
        return "a mapping"
    return getattr(tp, "__name__", str(tp))


def _bounds_text(meta: Mapping) -> str:
    parts = []
    for key, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
        if meta.get(key) is not None:
            parts.append(f"{sym} {meta[key]:g}")
    if meta.get("nonzero"):
        parts.append("!= 0")
    return " and ".join(parts)


def _show(value: Any) -> str:
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**60:
        return f"an integer of {len(str(abs(value)))} digits"
    try:
        text = repr(value)
    except (ValueError, RecursionError):  # an object too large or too deep to show
        return f"a {type(value).__name__}"
    return text if len(text) <= 60 else text[:57] + "..."


def _check_number(value: float, meta: Mapping, where: str) -> None:
    if not math.isfinite(value):
        raise ConfigError(f"{where}: must be a finite number, got {value}")
    for key, ok, sym in (
        ("gt", lambda v, b: v > b, ">"),
        ("ge", lambda v, b: v >= b, ">="),
        ("lt", lambda v, b: v < b, "<"),
        ("le", lambda v, b: v <= b, "<="),
    ):
        bound = meta.get(key)
        if bound is not None and not ok(value, bound):
            unit = f" {meta['unit']}" if meta.get("unit") else ""
            raise ConfigError(f"{where}: must be {sym} {bound:g}{unit}, got {value:g}")
    if meta.get("nonzero") and value == 0:
        raise ConfigError(f"{where}: must not be 0")


def _convert(tp: Any, value: Any, meta: Mapping, where: str, source: str, keypath: str) -> Any:
    origin = get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if value is None and type(None) in get_args(tp):
            return None
        if len(args) == 1:
            return _convert(args[0], value, meta, where, source, keypath)
        errors = []
        for arg in args:
            try:
                return _convert(arg, value, meta, where, source, keypath)
            except ConfigError as exc:
                errors.append(exc)
        # a value of the right kind for one of the types but out of its bounds: say which bound
        specific = [e for e in errors if not str(e).startswith(f"{where}: expected ")]
        if specific:
            raise specific[0]
        raise ConfigError(f"{where}: expected {_describe(tp)}, got {_show(value)}")
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {_show(value)}")
        try:
            value = float(value)
        except OverflowError:  # an integer beyond the float range (1 followed by 400 zeros)
            raise ConfigError(f"{where}: must be a finite number, got an integer of {len(str(value))} digits") from None
        _check_number(value, meta, where)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (
            isinstance(value, float) and not value.is_integer()
        ):
            raise ConfigError(f"{where}: expected an integer, got {_show(value)}")
        value = int(value)
        if abs(value) > INT_MAX:
            raise ConfigError(f"{where}: must be an integer of at most 2**63-1 in size, got {_show(value)}")
        _check_number(float(value), meta, where)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {_show(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {_show(value)}")
        if "\0" in value:
            raise ConfigError(f"{where}: must not contain a NUL byte")
        if len(value) > MAX_STR:
            raise ConfigError(f"{where}: a string of {len(value)} characters is too long (at most {MAX_STR})")
        return value
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices or isinstance(value, bool) != any(isinstance(c, bool) for c in choices):
            near = close_match(str(value), [str(c) for c in choices])
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise ConfigError(
                f"{where}: expected one of {', '.join(repr(c) for c in choices)}, got {_show(value)}{hint}"
            )
        return value
    if origin is tuple:
        targs = get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected {_describe(tp)}, got {_show(value)}")
        item_types: list[Any]
        if len(targs) == 2 and targs[1] is Ellipsis:
            item_types = [targs[0]] * len(value)
        else:
            item_types = list(targs)
            if len(value) != len(targs):
                raise ConfigError(f"{where}: expected a list of {len(targs)} values, got {len(value)}")
        return tuple(
            _convert(t, v, meta, f"{where}[{i}]", source, f"{keypath}[{i}]")
            for i, (t, v) in enumerate(zip(item_types, value))
        )
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return parse(tp, value, source=source, path=keypath)  # a kind's section: its from_config
    if tp is dict or origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {_show(value)}")
        return dict(value)
    if tp is Any:
        return value
    raise TypeError(f"config schema uses an unsupported type {tp!r}")  # a bug in ieap-rt, not user error


_HINTS_CACHE: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    if cls not in _HINTS_CACHE:
        _HINTS_CACHE[cls] = typing.get_type_hints(cls)
    return _HINTS_CACHE[cls]


def close_match(word: str, known: list[str]) -> list[str]:
    """The nearest of ``known`` to ``word`` (difflib's, imported only for an error: ~4 ms a command)."""
    import difflib

    return difflib.get_close_matches(word, known, n=1)


def unknown_key(key: Any, known: list[str], *, source: str, path: str) -> ConfigError:
    """The one-line error of a key that is none of ``known`` (with the nearest known one, if any)."""
    near = close_match(str(key), known)
    hint = f" (did you mean {near[0]!r}?)" if near else f"; known keys: {', '.join(known)}"
    shown = str(key) if str(key).isprintable() else repr(str(key))
    shown = shown if len(shown) <= 60 else shown[:57] + "..."
    kp = f"{path}.{shown}" if path else shown
    return ConfigError(f"{source}: {kp}: unknown key{hint}")


def parse(cls: type[T], data: Any, *, source: str = "<config>", path: str = "") -> T:
    """Build and validate an instance of the dataclass ``cls`` from a mapping (a schema with its own
    ``from_config`` parses itself: a kind's section, read the same at the top or nested).

    Parameters
    ----------
    cls
        A (frozen) dataclass whose fields are declared with :func:`param`.
    data
        The mapping, as ``yaml.safe_load`` gives it.
    source
        The file name (or another label) put at the start of every error message.
    path
        The key path of this section inside the file (``"controller.hinf"``), for messages.

    Raises
    ------
    ConfigError
        One line: ``SOURCE: key.path: what was expected, got what``.
    """
    custom = getattr(cls, "from_config", None)
    if custom is not None:
        return custom(data, source=source, path=path)
    return parse_fields(cls, data, source=source, path=path)


def parse_fields(cls: type[T], data: Any, *, source: str = "<config>", path: str = "") -> T:
    """:func:`parse` by the dataclass's own fields (what a ``from_config`` calls for its own keys)."""
    where = f"{source}: {path}" if path else source
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a mapping (section), got {_show(data)}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    hints = _hints(cls)
    for key in data:
        if key not in fields:
            raise unknown_key(key, list(fields), source=source, path=path)
    kwargs = {}
    for name, f in fields.items():
        kp = f"{path}.{name}" if path else name
        if name not in data:
            if f.default is _MISSING and f.default_factory is _MISSING:
                what = _describe(hints[name])
                bounds = _bounds_text(f.metadata)
                unit = f.metadata.get("unit", "")
                extra = ", ".join(x for x in (bounds, unit) if x)
                raise ConfigError(f"{source}: {kp}: missing (expected {what}{', ' + extra if extra else ''})")
            continue
        kwargs[name] = _convert(hints[name], data[name], f.metadata, f"{source}: {kp}", source, kp)
    obj = cls(**kwargs)
    object.__setattr__(obj, _WRITTEN, frozenset(str(k) for k in data))
    validate = getattr(obj, "validate", None)
    if validate is not None:
        try:
            validate()
        except FieldError as exc:
            kp = f"{path}.{exc.key}" if path else exc.key
            raise ConfigError(f"{source}: {kp}: {exc.message}") from None
    return obj


def load(cls: type[T], path: str | Path) -> T:
    """Read ``path`` and parse it as ``cls`` (see :func:`parse`)."""
    return parse(cls, read_yaml(path), source=str(path))


def to_dict(obj: Any) -> Any:
    """A dataclass config as plain YAML-able data (tuples become lists)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        custom = getattr(obj, "to_data", None)  # the inverse of a section's from_config
        if custom is not None:
            return custom()
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def dump_yaml(obj: Any) -> str:
    """The fully resolved config as YAML text (for run files and reports)."""
    return yaml.safe_dump(to_dict(obj), sort_keys=False, default_flow_style=None)
