"""Scenario TOML files as wire requests, through the `swarmgear request` CLI subcommand.

The scenario rules (keys, units, defaults, validation) have one home, the Rust CLI; this module
only runs it. The binary is `$SWARMGEAR_CLI`, else `swarmgear` on PATH.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
from typing import Optional, Union

from . import pb
from .errors import CliNotFoundError, ScenarioError

KINDS = ("formation", "gait", "mission")
REQUESTS = {
    "formation": pb.swarmgear.TuneFormationRequest,
    "gait": pb.swarmgear.TuneGaitRequest,
    "mission": pb.swarmgear.TuneMissionRequest,
}


def cli_path() -> str:
    """The `swarmgear` binary: `$SWARMGEAR_CLI`, else `swarmgear` on PATH."""
    configured = os.environ.get("SWARMGEAR_CLI")
    if configured:
        if not (os.path.isfile(configured) and os.access(configured, os.X_OK)):
            raise CliNotFoundError(f"SWARMGEAR_CLI={configured} is not an executable file")
        return configured
    found = shutil.which("swarmgear")
    if found is None:
        raise CliNotFoundError(
            "reading a scenario TOML needs the `swarmgear` CLI: put it on PATH or set SWARMGEAR_CLI "
            "(build it with `cargo build -p swarmgear-client --bin swarmgear`), or pass a dict or "
            "a request message instead of a file"
        )
    return found


def guess_kind(path: Union[str, os.PathLike]) -> str:
    """The request a scenario most likely means: `mission` with `[gait]` and a walking leader
    (or a `[formation]`), `gait` with `[gait]` only, else `formation`."""
    try:
        import tomllib
    except ImportError:  # Python 3.10: no TOML reader in the standard library.
        return "formation"
    try:
        data = tomllib.loads(pathlib.Path(path).read_text())
    except (OSError, ValueError):
        return "formation"  # `swarmgear request` reports the real problem.
    if "gait" not in data:
        return "formation"
    walking = data.get("leader", {}).get("generator") == "walk"
    return "mission" if walking or "formation" in data else "gait"


def load_request(path: Union[str, os.PathLike], kind: Optional[str] = None, *, seed: Optional[int] = None):
    """The wire request `swarmgear --server` would send for the scenario at `path`.

    `kind` is "formation", "gait" or "mission" (default: `guess_kind`); `seed` overrides the
    scenario's. Raises `ScenarioError` (with the CLI's message naming the key and line) for a bad
    file and `CliNotFoundError` without the CLI.
    """
    kind = kind or guess_kind(path)
    if kind not in KINDS:
        raise ValueError(f"a scenario file gives a {'/'.join(KINDS)} request, not {kind!r}")
    args = [cli_path(), "request", kind, os.fspath(path)]
    if seed is not None:
        args += ["--seed", str(seed)]
    # Nothing is sent by `request`; keep the CLI's remote-mode variables out of its way anyway.
    env = {k: v for k, v in os.environ.items() if k not in ("SWARMGEAR_SERVER", "SWARMGEAR_TOKEN")}
    done = subprocess.run(args, capture_output=True, env=env, check=False)
    if done.returncode != 0:
        message = done.stderr.decode(errors="replace").strip()
        if message.startswith("error: "):
            message = message[len("error: "):]
        raise ScenarioError(os.fspath(path), done.returncode, message)
    return REQUESTS[kind].FromString(done.stdout)
