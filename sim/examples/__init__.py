"""The example missions, shipped in the package so that an installed ``swarm-mission`` has
something to run outside the repository: ``swarm-mission run paper`` takes the built-in
``paper.toml``, and ``swarm-mission examples DIR`` copies them all out for editing.

The files here are copies of the repository's ``examples/*.toml`` (which the docs and
tests name); ``tests/unit/test_examples_package.py`` fails when the two differ.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path
from typing import Any

from swarm_agent.errors import ConfigError

HERE = Path(__file__).resolve().parent
SUFFIX = ".toml"
DEFAULT_DIR = Path("swarm-search-examples")


def builtin_names() -> list[str]:
    """Every built-in mission's name: its path under this folder without ``.toml``
    (``paper``, ``robustness/lab-like``), sorted."""
    return sorted(p.relative_to(HERE).with_suffix("").as_posix() for p in HERE.rglob(f"*{SUFFIX}"))


def builtin_path(name: str) -> Path | None:
    """The packaged file of built-in mission ``name`` (``.toml`` optional), or None."""
    stem = name.removesuffix(SUFFIX)
    return HERE / f"{stem}{SUFFIX}" if stem in builtin_names() else None


def resolve_mission_path(text: str | Path) -> Path:
    """The mission file a command line names: an existing path as it is (a file in the
    current folder wins over a built-in of the same name), else a built-in mission.

    Why here and not in ``load_mission``: only the commands a user types take names; the
    run specs and every child process get the resolved, absolute path.
    """
    path = Path(text)
    if path.is_file():
        return path
    packaged = builtin_path(str(text))
    if packaged is not None:
        return packaged
    if path.exists():
        return path  # a folder, say: load_mission says what is wrong with it
    names = ", ".join(builtin_names())
    raise ConfigError(
        "mission file", f"cannot read {text}: no such file, nor a built-in mission ({names})"
    )


def copy_examples(target: Path) -> list[Path]:
    """Copy every built-in mission into ``target`` (keeping ``robustness/``); refuses to
    overwrite a file that is already there, so that edited copies are never lost."""
    sources = [HERE / f"{name}{SUFFIX}" for name in builtin_names()]
    destinations = [target / s.relative_to(HERE) for s in sources]
    existing = [str(d) for d in destinations if d.exists()]
    if existing:
        raise ConfigError("DIR", f"would overwrite {', '.join(existing)}; choose another folder")
    for source, destination in zip(sources, destinations, strict=True):
        destination.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source, destination)
    return destinations


def examples_command(args: argparse.Namespace) -> int:
    target: Path = args.dir
    written = copy_examples(target)
    for path in written:
        print(path)
    print(f"{len(written)} example missions in {target}; run one with: "
          f"swarm-mission run {target / 'demo.toml'}")  # fmt: skip
    return 0


def add_parsers(commands: Any) -> None:
    examples = commands.add_parser(
        "examples",
        help="copy the built-in example missions into a folder",
        description=(
            "Copy the example missions that ship with swarm-search (demo, paper, lab and the "
            "robustness study) into DIR, to read and edit. run and campaign also take a "
            f"built-in name instead of a file: {', '.join(builtin_names())}."
        ),
    )
    examples.set_defaults(func=examples_command)
    examples.add_argument(
        "dir",
        metavar="DIR",
        type=Path,
        nargs="?",
        default=DEFAULT_DIR,
        help=f"where to copy them (default: ./{DEFAULT_DIR})",
    )
