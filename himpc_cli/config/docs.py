"""The documentation of config keys, read from the dataclass schemas: every field's
docstring (the string literal right below it, as in ``schema.py``) and the unit it
states in brackets (``[m]``, ``[rad/s]``, ``[-]``), for ``himpc <stage> --help``.

Docstrings of dataclass fields are not kept by Python at runtime, so they are read from
the class's source with ``ast`` (cached per class; a class without source, e.g. a frozen
build, simply has no docs).
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import re
import textwrap
from dataclasses import dataclass
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

_UNIT = re.compile(r"\[([^\[\],;=]{1,14})\]")
"""A bracketed unit: short, no comma (``[0, 1]`` is an interval, not a unit)."""


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """Field name -> docstring (whitespace collapsed) of dataclass ``cls`` and its bases."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):
            continue
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for node, after in zip(body, body[1:], strict=False):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)
            ):
                docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def plain(doc: str) -> str:
    """``doc`` without reST literal markers (````x```` → ``x``)."""
    return doc.replace("``", "")


def unit_of(doc: str) -> str:
    """The first bracketed unit the first sentence of a docstring states (``""`` if
    none)."""
    match = _UNIT.search(first_sentence(doc))
    return match.group(1).strip() if match else ""


def first_sentence(doc: str) -> str:
    """The docstring up to the end of its first sentence (``. `` outside brackets)."""
    depth = 0
    for i, char in enumerate(doc):
        depth += char in "([{"
        depth -= char in ")]}"
        if (
            char == "."
            and depth <= 0
            and (i + 1 == len(doc) or doc[i + 1] == " ")
            and doc[max(i - 1, 0)] != "."
            and i >= 3
        ):  # not an ellipsis "..."
            return doc[: i + 1]
    return doc


@dataclass(frozen=True)
class KeyDoc:
    """One documented config key."""

    key: str
    """Dotted key, e.g. ``path.duration``."""
    default: str
    """The composed default, as in an override (``???``: required)."""
    unit: str
    """Unit from the docstring (``""`` if none stated)."""
    doc: str
    """The field's docstring."""


def _format(value: Any) -> str:
    if isinstance(value, DictConfig | ListConfig):
        value = OmegaConf.to_container(value, resolve=False)
    if value is None:
        return "null"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, str):
        return value
    return str(value).replace("'", "")


def config_keys(cfg: DictConfig, prefix: str = "") -> list[KeyDoc]:
    """Every leaf key of a composed stage config with its default, unit and docstring
    (the schema of each node: ``OmegaConf.get_type``; keys a schema does not document get
    an empty doc). Dicts and lists typed as fields are leaves."""
    out: list[KeyDoc] = []
    schema = OmegaConf.get_type(cfg)
    docs = field_docs(schema) if schema is not None and dataclasses.is_dataclass(schema) else {}
    for key in cfg.keys():
        name = f"{prefix}{key}"
        if OmegaConf.is_missing(cfg, key):
            out.append(KeyDoc(name, "???", unit_of(docs.get(str(key), "")), docs.get(str(key), "")))
            continue
        node = cfg._get_node(key)
        child_type = OmegaConf.get_type(node) if isinstance(node, DictConfig) else None
        if (
            isinstance(node, DictConfig)
            and child_type is not None
            and dataclasses.is_dataclass(child_type)
        ):
            out.extend(config_keys(node, f"{name}."))
            continue
        doc = docs.get(str(key), "")
        value = node._value() if not isinstance(node, DictConfig | ListConfig) else node
        out.append(KeyDoc(name, _format(value), unit_of(doc), doc))
    return out
