"""Typed commands on click: the small part of typer's API that `arf` uses, built lazily.

Why not typer: `import typer` alone takes about as long as Python's own start-up, and typer
0.2x coerces every option through pydantic, so `arf --help` cost 3-5x `python -c pass`
(docs/dependencies.md has the figures). click is what typer runs on; this module keeps the
typer spelling of the command modules (`def cmd(path: Path = Argument(..., callback=...),
as_json: bool = Option(False, "--json"))`) and turns a function into a `click.Command` only
when that command is run or asked for its help:

1. `App.command()` records the function; nothing is inspected at import.
2. `App.to_click()` gives a group whose sub-commands are built on first use (`--help` of the
   root lists them from their docstrings without building one).
3. Building reads each parameter's annotation as text (`Path | None`, `list[str]`, ...): no
   `typing.get_type_hints`, so names imported only for type checking never need to exist.

Callbacks take the value alone (`input_file(value)`), as with typer. Bool options without an
explicit name get `--name/--no-name`; `Option(...)` (Ellipsis) is required.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import click
from click import Abort, Context, confirm, echo, prompt
from click.exceptions import Exit

__all__ = ["Abort", "App", "Argument", "Context", "Exit", "Option", "confirm", "echo", "prompt"]


@dataclass
class _Param:
    default: Any
    decls: tuple[str, ...]
    help: str | None = None
    callback: Callable[[Any], Any] | None = None
    min: float | None = None
    max: float | None = None
    metavar: str | None = None
    hidden: bool = False


class _OptionInfo(_Param):
    pass


class _ArgumentInfo(_Param):
    pass


def Option(default: Any = None, *decls: str, help: str | None = None,  # noqa: N802 (typer's spelling)
           callback: Callable[[Any], Any] | None = None, min: float | None = None,
           max: float | None = None, metavar: str | None = None, hidden: bool = False) -> Any:
    """An option, as `typer.Option`: the default (`...` for required), then its names."""
    return _OptionInfo(default, decls, help, callback, min, max, metavar, hidden)


def Argument(default: Any = ..., *, help: str | None = None,  # noqa: N802
             callback: Callable[[Any], Any] | None = None, metavar: str | None = None) -> Any:
    """A positional argument, as `typer.Argument`: `...` for required, else its default."""
    return _ArgumentInfo(default, (), help, callback, None, None, metavar)


_SCALARS: dict[str, Any] = {"str": str, "int": int, "float": float, "bool": bool}


def _click_type(text: str, info: _Param) -> tuple[Any, bool]:
    """The click type for an annotation written as text, and whether it takes many values."""
    text = text.replace(" ", "")
    if text.startswith("Optional[") and text.endswith("]"):
        text = text[len("Optional["):-1]
    text = text.removesuffix("|None").removeprefix("None|")
    many = text.startswith("list[") and text.endswith("]")
    if many:
        text = text[len("list["):-1]
    if text == "Path":
        from pathlib import Path  # when a command is built: `arf --help` does not import pathlib

        return click.Path(path_type=Path), many
    if text in ("int", "float") and (info.min is not None or info.max is not None):
        if text == "int":
            return click.IntRange(min=None if info.min is None else int(info.min),
                                  max=None if info.max is None else int(info.max)), many
        return click.FloatRange(min=info.min, max=info.max), many
    if text in _SCALARS:
        return _SCALARS[text], many
    raise TypeError(f"unsupported parameter annotation {text!r}")


def _value_callback(info: _Param, many: bool) -> Callable[[Context, click.Parameter, Any], Any]:
    def convert(ctx: Context, param: click.Parameter, value: Any) -> Any:
        if many and value is not None:
            value = list(value)
        return info.callback(value) if info.callback is not None else value

    return convert


def _build_params(func: Callable[..., Any]) -> tuple[list[click.Parameter], str | None]:
    params: list[click.Parameter] = []
    context_name = None
    for p in inspect.signature(func, eval_str=False).parameters.values():
        annotation = p.annotation if isinstance(p.annotation, str) else getattr(p.annotation, "__name__", "str")
        if annotation.rsplit(".", 1)[-1] == "Context":
            context_name = p.name
            continue
        info = p.default
        if not isinstance(info, _Param):
            info = _OptionInfo(p.default if p.default is not inspect.Parameter.empty else ..., ())
        kind, many = _click_type(annotation, info)
        required = info.default is ...
        default = None if required else info.default
        if many and default is not None:
            default = list(default)
        callback = _value_callback(info, many)
        # A required parameter gets no `default` at all: click 8.3+ takes an explicit None as a
        # value given, and would hand it to the command instead of saying the argument is missing.
        defaults: dict[str, Any] = {} if required else {"default": default}
        if isinstance(info, _ArgumentInfo):
            params.append(_HelpfulArgument([p.name], type=kind, required=required and not many,
                                           nargs=-1 if many else 1, **({} if many else defaults),
                                           callback=callback, metavar=info.metavar or p.name.upper(),
                                           help=info.help))
            continue
        decls = list(info.decls) or [f"--{p.name.replace('_', '-')}"]
        if kind is bool and not info.decls:
            decls = [f"--{p.name.replace('_', '-')}/--no-{p.name.replace('_', '-')}"]
        flag = kind is bool and not any("/" in d for d in decls)
        params.append(click.Option([*decls, p.name], type=None if flag else kind, is_flag=flag or None,
                                   required=required, **defaults, multiple=many, callback=callback,
                                   help=info.help, metavar=info.metavar, hidden=info.hidden,
                                   show_default=not flag and not required and default not in (None, [], ())))
    return params, context_name


class _HelpfulArgument(click.Argument):
    """An argument with help text, listed under "Arguments:" (click shows none by itself)."""

    def __init__(self, *args: Any, help: str | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.help = help


class _Command(click.Command):
    """A command whose arguments are listed with their help (click 8.2+ shows argument help)."""


def _doc(func: Callable[..., Any]) -> str:
    return inspect.cleandoc(func.__doc__ or "")


def build_command(name: str, func: Callable[..., Any],
                  context_settings: Mapping[str, Any] | None = None) -> click.Command:
    """`func` as a click command named `name` (its docstring is the help)."""
    params, context_name = _build_params(func)

    def run(**kwargs: Any) -> Any:
        if context_name is not None:
            kwargs[context_name] = click.get_current_context()
        return func(**kwargs)

    return _Command(name, params=params, callback=run, help=_doc(func), context_settings=dict(context_settings or {}))


def short_help(func: Callable[..., Any] | None, help_text: str | None) -> str:
    """The first sentence of a command's help, as the root's command list shows it."""
    text = " ".join((help_text or (_doc(func) if func else "")).split("\n\n", 1)[0].split())
    end = text.find(". ")
    text = text[: end + 1] if end >= 0 else text
    return text if len(text) <= 120 else text[:117].rstrip() + "..."


@dataclass
class App:
    """A group of commands, as `typer.Typer`: commands and sub-groups are recorded, not built."""

    name: str | None = None
    help: str | None = None
    no_args_is_help: bool = False
    commands: dict[str, Callable[..., Any]] = field(default_factory=dict)
    groups: dict[str, App] = field(default_factory=dict)
    foreign: dict[str, Any] = field(default_factory=dict)  # plugin groups built with typer itself

    def command(self, name: str | None = None) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
        def add(func: Callable[..., Any]) -> Callable[..., Any]:
            self.commands[name or func.__name__.strip("_").replace("_", "-")] = func
            return func

        return add

    def add_typer(self, group: Any, name: str | None = None, help: str | None = None) -> None:
        """Add a sub-group: an `App`, or a `typer.Typer` from a plugin (run by typer itself)."""
        if isinstance(group, App):
            if help:
                group.help = help
            self.groups[name or group.name or ""] = group
        else:
            self.foreign[name or group.info.name] = group

    def names(self) -> list[str]:
        return sorted({*self.commands, *self.groups, *self.foreign})

    def short_help(self, name: str) -> str:
        if name in self.commands:
            return short_help(self.commands[name], None)
        if name in self.groups:
            return short_help(None, self.groups[name].help)
        info = getattr(self.foreign[name], "info", None)
        return short_help(None, getattr(info, "help", None) or "")

    def build(self, name: str, context_settings: Mapping[str, Any] | None = None) -> click.Command | None:
        if name in self.commands:
            return build_command(name, self.commands[name], context_settings)
        if name in self.groups:
            return self.groups[name].to_click(name, context_settings)
        if name in self.foreign:
            return _foreign_command(name, self.foreign[name])
        return None

    def to_click(self, name: str, context_settings: Mapping[str, Any] | None = None) -> click.Group:
        return _LazyGroup(name, self, help=self.help, no_args_is_help=self.no_args_is_help,
                          context_settings=dict(context_settings or {}))


class _LazyGroup(click.Group):
    """A group of an `App`: sub-commands built when first asked for."""

    def __init__(self, name: str, app: App, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self.app = app

    def list_commands(self, ctx: Context) -> list[str]:
        return sorted({*self.app.names(), *self.commands})

    def get_command(self, ctx: Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in self.commands:
            built = self.app.build(cmd_name, self.context_settings)
            if built is None:
                return None
            self.commands[cmd_name] = built
        return self.commands[cmd_name]

    def format_commands(self, ctx: Context, formatter: click.HelpFormatter) -> None:
        rows = [(n, self.app.short_help(n) if n not in self.commands else self.commands[n].get_short_help_str(80))
                for n in self.list_commands(ctx) if not (n in self.commands and self.commands[n].hidden)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


def _foreign_command(name: str, group: Any) -> click.Command:
    """A plugin's typer group, run by typer's own click (typer vendors one): the arguments are
    handed over whole, and its exits and usage errors come back as ours."""

    @click.command(name, context_settings={"ignore_unknown_options": True, "allow_extra_args": True,
                                           "help_option_names": []}, add_help_option=False,
                   help=getattr(group.info, "help", None))
    @click.argument("args", nargs=-1, type=click.UNPROCESSED)
    def run(args: tuple[str, ...]) -> None:
        import typer
        import typer.main
        from typer._click import exceptions as typer_click

        group._add_completion = False  # the root `arf` has its own --install-completion
        group.rich_markup_mode = None
        command = typer.main.get_command(group)
        parent = click.get_current_context().find_root()
        try:
            code = command.main(list(args), prog_name=f"{parent.info_name} {name}", standalone_mode=False,
                                help_option_names=["-h", "--help"])
        except typer.Exit as e:
            raise Exit(e.exit_code) from None
        except typer_click.NoArgsIsHelpError as e:
            echo(e.format_message())
            raise Exit(2) from None
        except typer_click.ClickException as e:
            raise click.UsageError(e.format_message()) from None
        except typer.Abort:
            raise Abort() from None
        if isinstance(code, int) and code:
            raise Exit(code)

    return run
