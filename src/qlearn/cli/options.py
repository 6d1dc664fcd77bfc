"""Command-line options generated from a config dataclass: one option per field.

A field's name, type, default and its line in the class docstring's `Attributes:` section become
the option's flag, type, "(default ...)" note and help, so a field added to `TrainConfig` or
`DQNConfig` shows up in `qlearn train --help` with no other change. Typer reads a function's
signature, so `typer_command` gives a plain `**values` function the generated signature.

Every option defaults to None, meaning "not given": a preset then fills only what the user left
out, and the deep agents' own defaults apply where the tabular ones would not fit.
"""

from __future__ import annotations

import dataclasses
import inspect
import re
import types
import typing
from typing import Any, Callable, Optional

import typer
from rich.markup import escape

from qlearn.errors import QlearnError


@dataclasses.dataclass(frozen=True)
class Spelling:
    """Where a field's generated option is not what the command line has always said.

    Attributes:
        flag: the flag declaration, e.g. "--per/--no-per" (default: "--field-name", and
            "--field-name/--no-field-name" for a bool).
        help: help text instead of the docstring line.
    """

    flag: Optional[str] = None
    help: Optional[str] = None


@dataclasses.dataclass(frozen=True)
class ConfigOption:
    """One generated option.

    Attributes:
        field: the config field it sets (also the keyword the command receives).
        flag: the flag as a user types it, for messages ("--per").
        parameter: the command's `inspect.Parameter`, its default a `typer.Option`.
        parse: turns the option's text into the field's value (None: Typer's value as it is).
    """

    field: str
    flag: str
    parameter: inspect.Parameter
    parse: Optional[Callable[[str], Any]] = None

    def value(self, given: Any) -> Any:
        """The field's value from what Typer parsed (None stays None: not given)."""
        return given if given is None or self.parse is None else self.parse(given)


def field_docs(cls) -> dict[str, str]:
    """{field: its description} from the `Attributes:` section of `cls`'s docstring (continuation
    lines joined)."""
    docs: dict[str, str] = {}
    section = (cls.__doc__ or "").partition("Attributes:")[2]
    current = None
    for line in section.splitlines():
        entry = re.match(r"\s{4,8}(\w+): (.*)", line)
        if entry and entry.group(1) in {f.name for f in dataclasses.fields(cls)}:
            current = entry.group(1)
            docs[current] = entry.group(2).strip()
        elif current and line.strip():
            docs[current] += " " + line.strip()
        elif not line.strip() and current:
            current = None  # a blank line ends the section's entries
    return docs


def _default_text(value: Any) -> Optional[str]:
    if value is None:
        return None
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, (list, tuple)):
        return ",".join(str(v) for v in value)
    return str(value)


def number_list(text: str, flag: str, kind=float):
    """A number, or a comma-separated list of numbers (a grid), from an option string."""
    try:
        values = [kind(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise QlearnError(f"{flag} {text!r} is not a number or a comma-separated list of numbers.") from None
    if not values:
        raise QlearnError(f"{flag} is empty; give a number such as 0.1.")
    return values[0] if len(values) == 1 else values


def whole_numbers(text: str, flag: str) -> tuple[int, ...]:
    """"64,64" -> (64, 64): sizes of at least 1."""
    example = f"e.g. {flag} 64,64"
    try:
        units = tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError:
        raise QlearnError(f"{flag} {text!r} is not a comma-separated list of layer sizes; {example}.") from None
    if not units or min(units) < 1:
        raise QlearnError(f"{flag} {text!r} needs at least one layer of at least 1 unit; {example}.")
    return units


def _kind(annotation) -> tuple[type, bool]:
    """(the plain type, whether None is allowed) of `int | None`, `Optional[float]`, `bool`, ..."""
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return (rest[0] if len(rest) == 1 else Any), True
    return annotation, False


def config_options(cls, *, skip: dict[str, str], spellings: dict[str, Spelling] | None = None,
                   grid_fields: tuple[str, ...] = (), panel: Optional[str] = None,
                   defaults: dict[str, Any] | None = None,
                   notes: dict[str, str] | None = None) -> list[ConfigOption]:
    """One option per field of the dataclass `cls`, in field order.

    Args:
        skip: {field: why it is not an option of its own} for fields the command handles itself.
        spellings: per-field flags and help that differ from the generated ones.
        grid_fields: fields that take a comma list of numbers (a grid); other `Any` fields take a number.
        panel: the help panel the options appear in (None: the main one).
        defaults: shown defaults that differ from the dataclass's (e.g. `tune`'s seeds).
        notes: extra text after the default, e.g. "; dqn 0.99".
    """
    spellings, defaults, notes = spellings or {}, defaults or {}, notes or {}
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    options = []
    for field in dataclasses.fields(cls):
        if field.name in skip:
            continue
        kind, _ = _kind(hints[field.name])
        spelling = spellings.get(field.name, Spelling())
        default = defaults.get(field.name, field.default if field.default is not dataclasses.MISSING
                               else field.default_factory())  # type: ignore[misc]
        name = "--" + field.name.replace("_", "-")
        flag = spelling.flag or (f"{name}/--no-{name[2:]}" if kind is bool else name)
        parse, annotation, metavar = None, Optional[kind], None
        if field.name in grid_fields:
            parse, annotation, metavar = (lambda text, f=name: number_list(text, f)), Optional[str], "NUMBER[,...]"
        elif kind is Any:
            annotation = Optional[float]
        elif typing.get_origin(kind) is tuple:
            parse, annotation, metavar = (lambda text, f=name: whole_numbers(text, f)), Optional[str], "N[,N...]"
        elif kind not in (bool, int, float, str):
            raise TypeError(f"{cls.__name__}.{field.name}: no command-line type for {kind}; add it to `skip`.")
        text = spelling.help or docs.get(field.name) or field.name.replace("_", " ")
        text = text[0].upper() + text[1:]
        if field.name in grid_fields:
            text = text.rstrip(".") + "; a comma list trains a grid."
        shown = _default_text(default)
        if shown is not None or field.name in notes:
            text += f" (default {shown or 'none'}{notes.get(field.name, '')})"
        option = typer.Option(None, flag, help=escape(text), metavar=metavar, rich_help_panel=panel,
                              show_default=False)
        parameter = inspect.Parameter(field.name, inspect.Parameter.KEYWORD_ONLY, default=option,
                                      annotation=annotation)
        options.append(ConfigOption(field.name, flag.split("/")[0], parameter, parse))
    return options


def typer_command(function: Callable[..., Any], parameters: list[inspect.Parameter], name: str) -> Callable[..., Any]:
    """`function(**values)` with the signature `parameters`, which is what Typer reads.

    Raises TypeError when two options would share a name (a config field clashing with another
    option of the command): that is a bug in the command, not bad input.
    """
    names = [p.name for p in parameters]
    clashes = sorted({n for n in names if names.count(n) > 1})
    if clashes:
        raise TypeError(f"the {name} command has two options named {', '.join(clashes)}.")

    def command(**values):
        return function(**values)

    command.__signature__ = inspect.Signature(parameters)
    command.__annotations__ = {p.name: p.annotation for p in parameters}
    command.__name__ = command.__qualname__ = name.replace("-", "_") + "_command"
    command.__doc__ = function.__doc__
    return command
