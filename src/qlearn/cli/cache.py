"""`qlearn cache info` and `qlearn cache clear`: the cache folder, at once (imports no JAX).

Mounted on the main app with `app.add_typer(cache_app, name="cache")`.
"""

from __future__ import annotations

import json

import typer

from qlearn.cache.folder import JAX_DIR_VARIABLE, OFF_VARIABLE
from qlearn.cache.folder import clear as clear_cache
from qlearn.cache.folder import info as cache_info

cache_app = typer.Typer(add_completion=False, no_args_is_help=True,
                        help="The cache of compiled programs and per-env values: where it is, how big, clear it.")
_JSON_HELP = "Print a machine-readable JSON summary instead of text."


def _size(n_bytes: int) -> str:
    """Bytes for people: 0 B, 812 B, 4.2 kB, 37.0 MB."""
    size, unit = float(n_bytes), "B"
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if size < 1000 or unit == "TB":
            break
        size /= 1000
    return f"{int(size)} {unit}" if unit == "B" else f"{size:.1f} {unit}"


def info_lines(data: dict) -> list[str]:
    """`qlearn.cache.info()` as the lines `qlearn cache info` prints."""
    state = "on" if data["enabled"] else f"off ({OFF_VARIABLE} is set)"
    lines = [f"Cache folder: {data['path']} ({state})",
             f"  XLA executables:   {data['compiled']['entries']} in {_size(data['compiled']['bytes'])} "
             f"({data['compiled']['path']})",
             f"  exported programs: {data['programs']['entries']} in {_size(data['programs']['bytes'])} "
             f"({data['programs']['path']})",
             f"  per-env values:    {data['values']['entries']} in {_size(data['values']['bytes'])} "
             f"({data['values']['path']})",
             f"  total:             {_size(data['bytes'])}"]
    if data["jax_cache_dir"]:
        lines.append(f"JAX compiles into {data['jax_cache_dir']} instead ({JAX_DIR_VARIABLE} is set).")
    return lines


@cache_app.command("info")
def info_command(as_json: bool = typer.Option(False, "--json", help=_JSON_HELP)):
    """Where the cache is, whether it is on, and how big it is."""
    data = cache_info()
    typer.echo(json.dumps(data, indent=2) if as_json else "\n".join(info_lines(data)))


@cache_app.command("clear")
def clear_command(as_json: bool = typer.Option(False, "--json", help=_JSON_HELP)):
    """Delete the cached compiled programs and per-env values (the next run computes them again)."""
    data = clear_cache()
    typer.echo(json.dumps(data, indent=2) if as_json else
               f"Removed {data['removed_entries']} cache entries ({_size(data['removed_bytes'])}) from {data['path']}.")
