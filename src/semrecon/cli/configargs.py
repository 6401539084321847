"""Generate argparse options from a frozen config dataclass (see :mod:`semrecon.core.config`)."""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, Literal

__all__ = ["add_config_arguments", "config_from_args"]


def _unwrap_optional(annotation: Any) -> tuple[Any, bool]:
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        arguments = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(arguments) == 1:
            return arguments[0], True
    return annotation, False


def _dest(config_cls: type, name: str) -> str:
    return f"{config_cls.__name__}__{name}"


def add_config_arguments(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    config_cls: type,
    *,
    skip: tuple[str, ...] = (),
) -> None:
    """Add one ``--option`` per field of ``config_cls`` (fields with ``cli=False`` excepted).

    Booleans become ``--flag/--no-flag``, ``Literal`` choices become ``choices``, tuples of
    numbers take several values unless the field gives its own ``parse``.
    """
    hints = typing.get_type_hints(config_cls, include_extras=False)
    for field in dataclasses.fields(config_cls):
        meta = field.metadata
        if field.name in skip or not meta.get("cli", True):
            continue
        flag = meta.get("flag") or "--" + field.name.replace("_", "-")
        annotation, optional = _unwrap_optional(hints[field.name])
        default = (field.default if field.default is not dataclasses.MISSING
                   else field.default_factory() if field.default_factory is not dataclasses.MISSING
                   else None)
        shown = "" if default is None or default == () else f" (default: {_show(default)})"
        kwargs: dict[str, Any] = {
            "dest": _dest(config_cls, field.name),
            "default": argparse.SUPPRESS,
            # argparse %-formats help texts ("%(default)s"); a literal "0.55 %" would not be
            "help": ((meta.get("help") or "") + shown).replace("%", "%%"),
        }
        parse = meta.get("parse")
        if parse is not None:
            kwargs["type"] = parse
        elif annotation is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif typing.get_origin(annotation) is Literal:
            kwargs["choices"] = list(typing.get_args(annotation))
            kwargs["type"] = type(typing.get_args(annotation)[0])
        elif typing.get_origin(annotation) is tuple:
            element_types = [a for a in typing.get_args(annotation) if a is not Ellipsis]
            kwargs["type"] = element_types[0]
            kwargs["nargs"] = "+" if Ellipsis in typing.get_args(annotation) else len(element_types)
        elif annotation in (int, float, str, Path):
            kwargs["type"] = annotation
        elif optional:
            kwargs["type"] = str
        else:
            raise TypeError(f"no CLI rule for {config_cls.__name__}.{field.name}: {annotation}")
        if "action" not in kwargs and "choices" not in kwargs:
            # argparse would show the (class-qualified) dest; the field name reads better
            kwargs["metavar"] = meta.get("metavar") or field.name.upper()
        parser.add_argument(flag, **kwargs)


def _show(value: Any) -> str:
    if isinstance(value, tuple):
        return " ".join(str(v) for v in value)
    return str(value)


def config_from_args(config_cls: type, args: argparse.Namespace, **overrides: Any) -> Any:
    """Build ``config_cls`` from parsed arguments; unset options keep the class defaults."""
    values: dict[str, Any] = {}
    for field in dataclasses.fields(config_cls):
        dest = _dest(config_cls, field.name)
        if hasattr(args, dest):
            value = getattr(args, dest)
            values[field.name] = tuple(value) if isinstance(value, list) else value
    values.update(overrides)
    return config_cls(**values)
