"""One validation layer for the project's TOML files (scenarios, sweeps, design files).

Each file's structure is a tree of pydantic v2 models derived from ``Table`` (strict
types, unknown keys refused with a case-insensitive "did you mean", required keys
checked in file order), ``Finite``/``Positive``/``NonNegative`` floats that refuse
bools, strings, inf and nan, and ``tagged`` unions on ``kind`` (or another key).
``validate`` runs a model on the raw TOML dict and turns the first error into one line
naming the file, the table and the key::

    scenario.toml: [experiment] step_sise: unknown key (did you mean step_size?)
    sweep.toml: [dimension.a] range: lo 2.0 > hi 1.0
    my_design.toml: [G] den: expected a non-empty array

Checks that need more than the file (an FMU's model description, another table) are
a second pass in the loaders, which build their messages with ``where`` and
``suggest`` so that both passes read alike.

Why in ``model``: the layering is cosim -> fmu_build -> controllers -> model, and cosim
may use fmu_build only to turn a built-in name into an FMU. ``fmu_build.design_file``
and cosim's loaders both need this module, and the only package both may import is
the bottom one, ``model``. Nothing here knows the EHA; it depends on pydantic only.
"""
from __future__ import annotations

import difflib
import os
import stat
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Annotated, Any, ClassVar, NoReturn, Union

from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, ValidationError, model_validator
from pydantic_core import PydanticCustomError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "Table", "Finite", "Positive", "NonNegative", "Count", "tagged", "shaped", "fail", "suggest", "type_name",
    "validate", "format_error", "MAX_INPUT_MB", "MAX_DEPTH", "input_limit", "input_problem", "read_input",
    "decode_text", "too_deep", "parse_toml", "read_toml",
]

#: A finite float (an integer is taken as a float; bool, str, inf and nan are refused).
Finite = Annotated[float, Field(allow_inf_nan=False)]
#: A finite float > 0.
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
#: A finite float >= 0.
NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
#: An integer >= 1.
Count = Annotated[int, Field(ge=1)]


def type_name(value: Any) -> str:
    """The TOML name of a value's type.

    Parameters
    ----------
    value : Any
        A value read from TOML.

    Returns
    -------
    str
        "boolean", "integer", "float", "string", "array", "table" or the Python name.
    """
    names = {bool: "boolean", int: "integer", float: "float", str: "string", list: "array", dict: "table"}
    return names.get(type(value), type(value).__name__)


def suggest(name: str, choices: Iterable[str]) -> str:
    """`` (did you mean X?)`` for the closest of ``choices``, ignoring case; else "".

    Parameters
    ----------
    name : str
        The unknown name.
    choices : iterable of str
        The names that exist.

    Returns
    -------
    str
        The hint with a leading space, or an empty string when nothing is close.
    """
    choices = [str(c) for c in choices]
    lower = {}
    for c in choices:
        lower.setdefault(c.lower(), c)
    if name.lower() in lower:
        return f" (did you mean {lower[name.lower()]}?)"
    m = difflib.get_close_matches(name.lower(), list(lower), n=1)
    return f" (did you mean {lower[m[0]]}?)" if m else ""


def fail(message: str, key: str | tuple | None = None) -> NoReturn:
    """Raise a validation error with ``message`` (inside a validator).

    Parameters
    ----------
    message : str
        The problem, e.g. "must be > start_time (0.0), got 0.0".
    key : str or tuple, optional
        The key it concerns, relative to the table being validated (default: the
        location pydantic reports); a tuple for a key in a sub-table (``("G", "form")``).

    Returns
    -------
    NoReturn
        Always raises ``pydantic_core.PydanticCustomError``.
    """
    ctx = {"msg": message}
    if key is not None:
        ctx["key"] = key
    raise PydanticCustomError("invalid", "{msg}", ctx)


class Table(BaseModel):
    """Base of every file table: strict, frozen, unknown keys refused with a hint.

    ``what`` (a class attribute such as "a step signal") names the table in the
    messages about unknown and missing keys.
    """

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, populate_by_name=True)
    what: ClassVar[str] = ""

    @classmethod
    def keys(cls) -> list[str]:
        """The keys this table takes (TOML spelling).

        Returns
        -------
        list of str
            Field aliases, or names where there is no alias.
        """
        return [f.alias or n for n, f in cls.model_fields.items()]

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any) -> Any:
        if isinstance(data, BaseModel):
            return data
        if not isinstance(data, dict):
            raise PydanticCustomError("invalid", "{msg}", {"msg": f"expected a table, got {type_name(data)} {data!r}"})
        allowed = cls.keys()
        label = f" for {cls.what}" if cls.what else ""
        for k in data:
            if k not in allowed:
                hint = suggest(str(k), allowed) or f" (keys: {', '.join(allowed)})"
                raise PydanticCustomError("invalid", "{msg}", {"key": str(k), "msg": f"unknown key{label}{hint}"})
        for n, f in cls.model_fields.items():
            if f.is_required() and (f.alias or n) not in data:
                what = f" for {cls.what}" if cls.what else ""
                raise PydanticCustomError("invalid", "{msg}", {"key": f.alias or n, "msg": f"missing (required{what})"})
        return data


def tagged(*members: type[Table], noun: str, key: str = "kind", default=None, hint: str = ""):
    """A union of tables told apart by the value of ``key`` (a discriminated union).

    Parameters
    ----------
    *members : Table subclasses
        Each declares ``key`` as a ``Literal`` of one value, its tag.
    noun : str
        What the tag names in messages ("signal kind": "unknown signal kind 'x'").
    key : str
        The discriminating key.
    default : callable, optional
        ``default(table) -> tag or None`` for a table without ``key``.
    hint : str
        The message when no tag can be found (default "missing (one of ...)").

    Returns
    -------
    typing.Annotated
        The annotation to use for a field.
    """
    tags = [m.model_fields[key].annotation.__args__[0] for m in members]

    def pick(v):
        tag = v.get(key, default(v) if default else None) if isinstance(v, dict) else getattr(v, key, None)
        return None if tag is None else f"<{tag}>"

    union = Union[tuple(Annotated[m, Tag(f"<{t}>")] for m, t in zip(members, tags))]  # noqa: UP007
    error_type = f"tag_{len(_TAGGED)}"  # the context lives here: a dict would make the annotation unhashable
    _TAGGED[error_type] = {"key": key, "noun": noun, "tags": ", ".join(tags), "hint": hint}
    return Annotated[union, Discriminator(pick, custom_error_type=error_type, custom_error_message="bad tag")]


_TAGGED: dict[str, dict] = {}


def shaped(pick, hint: str, **members: type[Table]):
    """A union of tables told apart by their shape: ``pick(table)`` returns the name of
    the member (a key of ``members``) or None, which is an error with message ``hint``.

    Parameters
    ----------
    pick : callable
        ``pick(dict) -> str or None``.
    hint : str
        The message when ``pick`` returns None.
    **members : Table subclasses
        The members by name; names are shown nowhere (they are not keys of the file).

    Returns
    -------
    typing.Annotated
        The annotation to use for a field.
    """
    union = Union[tuple(Annotated[m, Tag(f"<{t}>")] for t, m in members.items())]  # noqa: UP007
    error_type = f"tag_{len(_TAGGED)}"
    _TAGGED[error_type] = {"key": None, "hint": hint}

    def tag(v):
        name = pick(v) if isinstance(v, dict) else None
        return None if name is None else f"<{name}>"

    return Annotated[union, Discriminator(tag, custom_error_type=error_type, custom_error_message="bad shape")]


def _num(x) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def _problem(e: dict) -> str:
    t, v, ctx = e["type"], e.get("input"), e.get("ctx") or {}
    got = f"{type_name(v)} {v!r}"
    if t == "invalid":
        return ctx["msg"]
    if t in _TAGGED:
        ctx = _TAGGED[t]
        if not isinstance(v, dict):
            return f"expected a table, got {got}"
        tag = v.get(ctx["key"]) if ctx["key"] else None
        if tag is None:
            return ctx["hint"] or f"missing (one of {ctx['tags']})"
        return f"unknown {ctx['noun']} {tag!r} (one of {ctx['tags']})"
    simple = {
        "float_type": "expected a number", "int_type": "expected an integer", "bool_type": "expected true or false",
        "string_type": "expected a string", "list_type": "expected an array", "tuple_type": "expected an array",
        "dict_type": "expected a table", "model_type": "expected a table",
    }
    if t in simple:
        return f"{simple[t]}, got {got}"
    if t == "finite_number":
        return f"must be finite, got {v!r}"
    for op, sym in (("greater_than", ">"), ("greater_than_equal", ">="), ("less_than", "<"), ("less_than_equal", "<=")):
        if t == op:
            bound = next(iter(ctx.values()))
            return f"must be {sym} {_num(bound)}, got {v!r}"
    if t == "literal_error":
        return f"must be {ctx['expected']}, got {v!r}"
    if t == "too_short":
        if ctx.get("min_length") == 1:
            return "expected a non-empty table" if isinstance(v, dict) else "expected a non-empty array"
        return f"expected at least {ctx.get('min_length')} entries, got {len(v)}"
    if t == "too_long":
        return f"expected at most {ctx.get('max_length')} entries, got {len(v)}"
    if t == "missing":
        return "missing (required)"
    msg = e.get("msg", t)
    return msg.removeprefix("Value error, ")


def _locate(loc: list, raw: Any, collections: Iterable[str]) -> tuple[str, str]:
    """(table header, dotted key) of a pydantic location in the raw TOML dict."""
    if not loc:
        return "", ""
    first, rest = loc[0], list(loc[1:])
    node = raw.get(first) if isinstance(raw, dict) else None
    header = ""
    if isinstance(node, list) and rest and isinstance(rest[0], int):
        header, node, rest = f"[[{first}]] #{rest[0] + 1}", node[rest[0]] if rest[0] < len(node) else None, rest[1:]
    elif first in collections and isinstance(node, dict) and rest:
        header, node, rest = f"[{first}.{rest[0]}]", node.get(rest[0]), rest[1:]
    elif isinstance(node, dict) and rest:
        header = f"[{first}]"
    else:
        node, rest = raw, list(loc)
    key = ""
    for part in rest:
        if isinstance(part, int):
            key += f"[{part}]"
            node = node[part] if isinstance(node, list) and part < len(node) else None
        elif isinstance(part, str) and part.startswith("<") and part.endswith(">"):
            continue  # a union tag (see tagged, shaped): not a key of the file
        elif isinstance(node, dict) and part in node:
            key += f".{part}" if key else str(part)
            node = node[part]
        else:
            key += f".{part}" if key else str(part)
            node = None
    return header, key


def format_error(exc: ValidationError, filename: str, raw: Any, collections: Iterable[str] = ()) -> str:
    """The one-line message of the first error: ``file: [table] key: problem``.

    Parameters
    ----------
    exc : pydantic.ValidationError
        The error of validating ``raw``.
    filename : str
        The file's name as shown to the user.
    raw : dict
        The TOML data that was validated (to tell tables from keys).
    collections : iterable of str
        Top-level keys whose entries are named tables (``[fmu.<name>]``).

    Returns
    -------
    str
        One line.
    """
    e = exc.errors(include_url=False)[0]
    loc = list(e["loc"])
    ctx = e.get("ctx") or {}
    if e["type"] in _TAGGED:
        ctx = _TAGGED[e["type"]] if isinstance(e.get("input"), dict) else {}
    if (e["type"] == "invalid" or e["type"] in _TAGGED) and ctx.get("key"):
        key = ctx["key"]
        loc.extend(key if isinstance(key, (tuple, list)) else [key])
    header, key = _locate(loc, raw, tuple(collections))
    where = " ".join(s for s in (header, key) if s)
    return f"{filename}: {where}: {_problem(e)}" if where else f"{filename}: {_problem(e)}"


def validate(model: type[BaseModel], raw: Any, filename: str, error: type[Exception], *,
             collections: Iterable[str] = (), context: dict | None = None):
    """Validate ``raw`` with ``model``; raise ``error`` with the one-line message.

    Parameters
    ----------
    model : pydantic model class
        The file's structure.
    raw : dict
        The TOML data.
    filename : str
        Name shown in messages.
    error : exception class
        Raised with the message (e.g. ``ScenarioError``).
    collections : iterable of str
        See ``format_error``.
    context : dict, optional
        Passed to the validators (e.g. the folder relative paths resolve against).

    Returns
    -------
    pydantic.BaseModel
        The validated instance of ``model``.
    """
    try:
        return model.model_validate(raw, context=context)
    except ValidationError as exc:
        raise error(format_error(exc, filename, raw, collections)) from None


#: Largest input file read (scenario, sweep and design files, tables, FMU archives) [MiB];
#: the environment variable ``EHA_MAX_INPUT_MB`` sets another limit.
MAX_INPUT_MB = 256

#: Deepest nesting of arrays and tables a TOML file may have (deeper: refused).
MAX_DEPTH = 64

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def input_limit() -> int:
    """The size limit of input files [bytes]: ``EHA_MAX_INPUT_MB`` MiB, else ``MAX_INPUT_MB``.

    Returns
    -------
    int
        Bytes; a malformed ``EHA_MAX_INPUT_MB`` raises ValueError with one line.
    """
    text = os.environ.get("EHA_MAX_INPUT_MB", "").strip()
    if not text:
        return MAX_INPUT_MB * 2**20
    try:
        mb = float(text)
    except ValueError:
        mb = float("nan")
    if not mb > 0 or mb == float("inf"):
        raise ValueError(f"EHA_MAX_INPUT_MB={text!r}: expected a size in MiB > 0")
    return max(1, round(mb * 2**20))


def _mib(n: float) -> str:
    return f"{n / 2**20:.4g} MiB"


def input_problem(path: Path, what: str = "file") -> str | None:
    """Why ``path`` cannot be read as an input, or None: it must exist, be a regular
    file (not a directory, FIFO or device) and be within ``input_limit()``.

    Parameters
    ----------
    path : pathlib.Path
        The file.
    what : str
        What it is ("scenario file", "file"), for the message of a missing file.

    Returns
    -------
    str or None
        The problem in a few words ("no such file", "not a regular file (a FIFO)"), to
        follow the file's name; None when the file can be read.
    """
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return f"no such {what}"
    except OSError as e:
        return f"cannot read ({e.strerror})"
    if not stat.S_ISREG(st.st_mode):
        kind = next((k for test, k in _KINDS if test(st.st_mode)), "not a file")
        return f"not a regular file ({kind})"
    try:
        limit = input_limit()
    except ValueError as e:
        return str(e)
    if st.st_size > limit:
        return f"{_mib(st.st_size)} exceeds the input size limit of {_mib(limit)} (EHA_MAX_INPUT_MB)"
    return None


def read_input(path: Path, what: str, error: type[Exception], shown: str | None = None) -> bytes:
    """The bytes of an input file, checked by ``input_problem`` and read up to the limit
    (a file that grows past it while read is refused alike).

    Parameters
    ----------
    path : pathlib.Path
        The file.
    what : str
        What it is, for the message of a missing file.
    error : exception class
        Raised with the one-line message.
    shown : str, optional
        The name messages start with (default the path).

    Returns
    -------
    bytes
        The file's content.
    """
    name = str(path) if shown is None else shown
    problem = input_problem(path, what)
    if problem:
        raise error(f"{name}: {problem}")
    limit = input_limit()
    try:
        with open(path, "rb") as fh:
            data = fh.read(limit + 1)
    except OSError as e:
        raise error(f"{name}: cannot read ({e.strerror})") from None
    if len(data) > limit:
        raise error(f"{name}: exceeds the input size limit of {_mib(limit)} (EHA_MAX_INPUT_MB)")
    return data


def decode_text(data: bytes, path: Path, error: type[Exception]) -> str:
    """``data`` as UTF-8 text; anything else raises ``error("<path>: not UTF-8 text")``.

    Parameters
    ----------
    data : bytes
        The file's content.
    path : pathlib.Path
        The file, for the message.
    error : exception class
        Raised with the one-line message.

    Returns
    -------
    str
        The text (a leading byte order mark removed).
    """
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise error(f"{path}: not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start})") from None


def too_deep(node: Any, limit: int = MAX_DEPTH) -> bool:
    """Whether arrays and tables nest deeper than ``limit`` levels in ``node``.

    Parameters
    ----------
    node : Any
        Parsed TOML data.
    limit : int
        Most levels allowed.

    Returns
    -------
    bool
        True when some value is nested deeper.
    """
    todo = [(node, 1)]
    while todo:
        v, depth = todo.pop()
        if isinstance(v, (dict, list)):
            if depth > limit:
                return True
            todo.extend((c, depth + 1) for c in (v.values() if isinstance(v, dict) else v))
    return False


def parse_toml(text: str, name: str, error: type[Exception]) -> dict:
    """Parse TOML text; a syntax error or nesting deeper than ``MAX_DEPTH`` raises
    ``error`` with one line starting with ``name``.

    Parameters
    ----------
    text : str
        The TOML document.
    name : str
        The file's name, for messages.
    error : exception class
        Raised on failure.

    Returns
    -------
    dict
        The parsed TOML.
    """
    deep = f"{name}: invalid TOML: arrays or tables nested deeper than {MAX_DEPTH} levels"
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{name}: invalid TOML: {e}") from None
    except RecursionError:
        raise error(deep) from None
    if too_deep(doc):
        raise error(deep)
    return doc


def read_toml(path: Path, what: str, error: type[Exception]) -> dict:
    """The TOML table of ``path``; a missing, unreadable, oversized or malformed file, or
    one that is not UTF-8 text, raises ``error`` with one line naming it.

    Parameters
    ----------
    path : pathlib.Path
        The file.
    what : str
        What it is ("scenario file"), for the message of a missing file.
    error : exception class
        Raised on failure.

    Returns
    -------
    dict
        The parsed TOML.
    """
    path = Path(path)
    text = decode_text(read_input(path, what, error), path, error)
    return parse_toml(text, path.name, error)
