"""One line for a YAML error in a config file: the file, the line and what is wrong.

Every config yaml is read with a safe loader: Hydra composes the packaged tree and the
user's ``--config-dir`` folders with ``OmegaConf.load`` (its loader derives from
``yaml.SafeLoader``), the stages read stored yaml with ``yaml.safe_load``. A python tag
(``!!python/object/apply:os.system``) is therefore never constructed, nothing runs: the
loader raises ``yaml.YAMLError`` as for a syntax error, and the stage runner turns that
into a ``UserError`` with the line ``yaml_error_line`` makes.
"""

from __future__ import annotations

import re

import yaml

from himpc_cli.errors import one_line

YAML_TAG_PREFIX = "tag:yaml.org,2002:"
"""The prefix the loader writes for a ``!!`` tag."""
_UNKNOWN_TAG = re.compile(r"could not determine a constructor for the tag '([^']*)'")


def _where(mark: object) -> str:
    name = getattr(mark, "name", None) or "<config>"
    return f"{name}, line {getattr(mark, 'line', 0) + 1}"


def yaml_error_line(exc: yaml.YAMLError) -> str:
    """``<file>, line <n>: <problem>`` for a loader error (a tag that is not plain YAML,
    a syntax error, a duplicate key), on one line."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    problem = getattr(exc, "problem", None)
    if mark is None or not problem:
        return one_line(f"config yaml: {exc}")
    unknown = _UNKNOWN_TAG.search(problem)
    if unknown:
        tag = unknown.group(1)
        shown = "!!" + tag[len(YAML_TAG_PREFIX) :] if tag.startswith(YAML_TAG_PREFIX) else tag
        kind = "python tags are" if shown.startswith("!!python/") else "tags are"
        return one_line(
            f"{_where(mark)}: tag '{shown}' refused ({kind} not allowed in "
            "config files: plain YAML only, nothing was run)"
        )
    context = getattr(exc, "context", None)
    context_mark = getattr(exc, "context_mark", None)
    detail = ""
    if context:
        at = (
            f" at line {context_mark.line + 1}"
            if context_mark is not None and context_mark.line != mark.line
            else ""
        )
        detail = f" ({context}{at})"
    return one_line(f"{_where(mark)}: YAML error: {problem}{detail}")
