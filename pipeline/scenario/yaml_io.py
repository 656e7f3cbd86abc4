"""Reading the project's YAML input files (scenarios, momentumopt contact plans) within fixed limits.

:func:`read_yaml` is the one reading path of every YAML file a user hands to mcsip. A file is refused, with ONE
:class:`~pipeline.errors.ScenarioError` that names the file (and the line and column where there is one), when it

- is missing, a directory or not a regular file;
- is larger than :data:`MAX_FILE_BYTES` (1 MiB; a scenario is a few kB);
- is not UTF-8 text, or holds a character YAML does not allow (NUL, other control characters: a binary file);
- is not valid YAML (syntax error: ``file:line:col``);
- uses an alias (``*name``): anchors may be written but never referenced, so that no value is expanded
  from another ("billion laughs") and every value has a line of its own in the file;
- nests lists and mappings deeper than :data:`MAX_DEPTH`, or has more than :data:`MAX_NODES` values:
  both are checked while the document is composed, before any value is built, so a hostile file stops at the
  limit (no recursion error, no time spent on the rest of it); libyaml's scanner, which reads ahead, may stop
  a deep flow collection (``[[[...``) at its own nesting limit first, a syntax error at the same place;
- holds an integer longer than :data:`MAX_INT_CHARS` characters or beyond +-2**63 (it could not be a float);
- holds a value that does not fit its tag (the date ``2001-13-45``, ``!!int abc``, ``!!map [1]``);
- repeats a key in a mapping, or uses a list or a mapping as a key.

The values come back as plain dicts, lists and scalars; mappings and sequences are :class:`YMap` and
:class:`YList`, which remember the line of each key and item. The parser is libyaml's when PyYAML has it
(much faster than the pure-Python one, which is the fallback) under PyYAML's own composer and safe
constructor. :func:`short_repr` is the bounded repr of a value that error messages show.
"""

from __future__ import annotations

import os
import re
import reprlib
from pathlib import Path
from typing import Any

import yaml
from yaml.composer import Composer
from yaml.constructor import SafeConstructor
from yaml.resolver import Resolver

from pipeline.errors import ScenarioError

#: Largest YAML input file [bytes]: 1 MiB, hundreds of times a scenario or a contact plan (a few kB).
MAX_FILE_BYTES = 1 << 20
#: Deepest nesting of lists and mappings (the top-level mapping is depth 1; a scenario nests 5 deep).
MAX_DEPTH = 20
#: Most values (scalars, lists and mappings, keys included) in one file; a scenario has hundreds.
MAX_NODES = 50_000
#: Longest integer literal [characters]; with the +-2**63 bound, every integer converts to a float.
MAX_INT_CHARS = 32
_MAX_INT = 1 << 63

# Characters YAML does not allow in a stream (YAML 1.1, 5.1; the pattern of PyYAML's reader).
_NON_PRINTABLE = re.compile("[^\x09\x0a\x0d\x20-\x7e\x85\xa0-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")

try:
    from yaml._yaml import CParser as _Parser
except ImportError:                                   # PyYAML without libyaml: the pure-Python parser
    from yaml.parser import Parser as _PyParser
    from yaml.reader import Reader
    from yaml.scanner import Scanner

    class _Parser(Reader, Scanner, _PyParser):        # type: ignore[no-redef]
        def __init__(self, stream):
            Reader.__init__(self, stream)
            Scanner.__init__(self)
            _PyParser.__init__(self)


class YMap(dict):
    """A YAML mapping that remembers the line of its start and of each key (1-based)."""

    line: int | None = None
    key_lines: dict


class YList(list):
    """A YAML sequence that remembers the line of its start and of each item (1-based)."""

    line: int | None = None
    item_lines: list


class _Refused(Exception):
    """A limit or rule of this module broken at ``mark`` (a YAML mark, 0-based line and column)."""

    def __init__(self, message: str, mark):
        super().__init__(message)
        self.message, self.mark = message, mark


class _Loader(Composer, _Parser, SafeConstructor, Resolver):
    """PyYAML's composer and safe constructor on top of the parser's event stream, with this module's limits.

    The composer comes first in the method order, so its ``compose_node`` (recursive, one call per value) runs
    instead of libyaml's; :meth:`compose_node` checks aliases, depth and node count before each value.
    """

    def __init__(self, text: str):
        _Parser.__init__(self, text)
        Composer.__init__(self)
        SafeConstructor.__init__(self)
        Resolver.__init__(self)
        self.depth = 0
        self.nodes = 0

    def compose_node(self, parent, index):
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent):
            raise _Refused(f"alias *{_cut(event.anchor, 40)} refused: aliases are not supported "
                           f"(write the value out)", event.start_mark)
        self.nodes += 1
        if self.nodes > MAX_NODES:
            raise _Refused(f"more than {MAX_NODES} values (MAX_NODES); is this the right file?", event.start_mark)
        if not isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
            return super().compose_node(parent, index)
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise _Refused(f"lists and mappings nested more than {MAX_DEPTH} deep (MAX_DEPTH)", event.start_mark)
        try:
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1

    def construct_object(self, node, deep=False):
        """SafeConstructor's, with the plain exceptions of its constructors (``2001-13-45`` as a date,
        ``!!int abc``, ``!!map [1]``) turned into an error at the node."""
        try:
            return super().construct_object(node, deep)
        except _CONSTRUCTOR_BUGS as exc:
            if not isinstance(node, yaml.Node):       # a malformed child: the caller's node has the mark
                raise
            raise _Refused(_cannot_construct(node, exc), node.start_mark) from None


#: What PyYAML's safe constructors raise, besides YAMLError, on a value that does not fit its tag.
_CONSTRUCTOR_BUGS = (ValueError, TypeError, AttributeError, KeyError, IndexError, OverflowError)


def _cannot_construct(node: yaml.Node, exc: Exception) -> str:
    """Message for a value PyYAML could not build: the value's excerpt, its tag and, for a ValueError, why."""
    tag = str(node.tag).removeprefix("tag:yaml.org,2002:")
    what = short_repr(node.value, 40) if isinstance(node, yaml.ScalarNode) else f"this {node.id}"
    why = f" ({_cut(exc, 80)})" if isinstance(exc, ValueError) else ""
    return f"cannot read {what} as a YAML {_cut(tag, 40)}{why}"


def _construct_mapping(loader: _Loader, node: yaml.MappingNode) -> YMap:
    loader.flatten_mapping(node)
    out = YMap()
    out.line = node.start_mark.line + 1
    out.key_lines = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        try:
            hash(key)
        except TypeError:
            raise _Refused(f"invalid mapping key (a list or mapping) {short_repr(key)}", key_node.start_mark) from None
        if key in out:
            raise _Refused(f"duplicate mapping key {short_repr(key)}; each key may appear once per mapping",
                           key_node.start_mark)
        out[key] = loader.construct_object(value_node, deep=True)
        out.key_lines[key] = key_node.start_mark.line + 1
    return out


def _construct_sequence(loader: _Loader, node: yaml.SequenceNode) -> YList:
    out = YList(loader.construct_object(child, deep=True) for child in node.value)
    out.line = node.start_mark.line + 1
    out.item_lines = [child.start_mark.line + 1 for child in node.value]
    return out


def _construct_int(loader: _Loader, node: yaml.ScalarNode) -> int:
    text = node.value
    if len(text) > MAX_INT_CHARS:
        raise _Refused(f"integer {_cut(text, 24)} ({len(text)} characters) is too long: at most "
                       f"{MAX_INT_CHARS} characters", node.start_mark)
    value = SafeConstructor.construct_yaml_int(loader, node)
    if abs(value) >= _MAX_INT:
        raise _Refused(f"integer {text} is out of range: |n| < 2**63", node.start_mark)
    return value


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _construct_sequence)
_Loader.add_constructor("tag:yaml.org,2002:int", _construct_int)


class _ShortRepr(reprlib.Repr):
    """reprlib with dict, list and str subclasses (YMap, YList) shown like their bases, and huge ints bounded."""

    def __init__(self):
        super().__init__()
        self.maxlevel, self.maxdict, self.maxlist, self.maxtuple, self.maxset = 3, 4, 6, 6, 6
        self.maxstring, self.maxother, self.maxlong = 48, 40, 40

    def repr1(self, x, level):
        if isinstance(x, bool) or x is None:
            return repr(x)
        if isinstance(x, dict):
            return self.repr_dict(x, level)
        if isinstance(x, list):
            return self.repr_list(x, level)
        if isinstance(x, str):
            return self.repr_str(str(x), level)
        if isinstance(x, (bytes, bytearray)):
            return repr(bytes(x[: self.maxstring])) + ("..." if len(x) > self.maxstring else "")
        if isinstance(x, int):
            return self.repr_int(int(x), level) if x.bit_length() < 128 else f"<integer of {x.bit_length()} bits>"
        return super().repr1(x, level)


_SHORT_REPR = _ShortRepr()


def short_repr(value: Any, limit: int = 60) -> str:
    """repr() of ``value`` cut to at most ``limit`` characters, without ever building the full repr.

    Lists, mappings and strings show their first items or characters (reprlib), so a value of any size, e.g.
    a whole 1 MiB file or a deeply nested list, costs only a few hundred characters of work.
    """
    text = _SHORT_REPR.repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def display_path(path: Path) -> str:
    """``path`` relative to the working directory if it is under it, else as given (for messages)."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def read_yaml(path: str | os.PathLike, *, what: str, where: str | None = None) -> Any:
    """The YAML document of a file, within the limits of this module (see the module docstring).

    ``what`` names the kind of file in messages ("scenario file", "momentumopt contact plan"), ``where`` the
    file (default: :func:`display_path`). Returns None for an empty document (only comments or nothing).
    Raises ScenarioError ``"<where>[:line[:col]]: <problem>"`` otherwise.
    """
    path = Path(path)
    where = where if where is not None else display_path(path)
    if not path.is_file():
        problem = "it is a directory" if path.is_dir() else ("not a regular file" if path.exists() else "not found")
        raise ScenarioError(f"{where}: cannot read the {what}: {problem}")
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(f"{where}: cannot read the {what}: {exc.strerror or exc}") from None
    if len(data) > MAX_FILE_BYTES:
        raise ScenarioError(f"{where}: the {what} is larger than {MAX_FILE_BYTES >> 20} MiB (MAX_FILE_BYTES): "
                            f"refused; a scenario or contact plan is a few kB")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{where}: the {what} is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
                            f"{exc.start}); expected a UTF-8 YAML file") from None
    bad = _NON_PRINTABLE.search(text)
    if bad:
        line, col = _line_col(text, bad.start())
        kind = "a binary file?" if bad.group() == "\x00" else "YAML allows no control characters"
        raise ScenarioError(f"{where}:{line}:{col}: the {what} holds the character U+{ord(bad.group()):04X} "
                            f"({kind}); expected a UTF-8 YAML text file")
    loader = _Loader(text)
    try:
        return loader.get_single_data()
    except _Refused as exc:
        raise ScenarioError(f"{where}:{exc.mark.line + 1}:{exc.mark.column + 1}: {exc.message}") from None
    except _CONSTRUCTOR_BUGS as exc:                  # raised outside construct_object (!!set, !!omap: deferred)
        raise ScenarioError(f"{where}: YAML error: a value does not fit its tag ({_cut(exc, 80)})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        loc = f"{where}:{mark.line + 1}:{mark.column + 1}" if mark is not None else where
        problem = getattr(exc, "problem", None) or str(exc)
        context = getattr(exc, "context", None)
        detail = f"{problem} ({context})" if context else problem
        kind = "YAML syntax error" if isinstance(exc, (yaml.scanner.ScannerError, yaml.parser.ParserError)) \
            else "YAML error"                          # composer (two documents), constructor (unknown tag)
        raise ScenarioError(f"{loc}: {kind}: {_cut(detail, 200)}") from None
    finally:
        loader.dispose()


def _line_col(text: str, pos: int) -> tuple[int, int]:
    """1-based line and column of character ``pos`` of ``text``."""
    line = text.count("\n", 0, pos) + 1
    return line, pos - (text.rfind("\n", 0, pos) + 1) + 1


def _cut(text: str, limit: int) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."
