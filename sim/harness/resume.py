"""What a results row was made from, so that a resumed study never mixes two studies.

Resuming used to match rows by run id alone: a changed seed, time limit or mission file
skipped every run and presented the old results as the new study. Every row now keeps a
fingerprint next to its ``RunSpec``: a digest of the mission as it applies to the row's
case (comments, other cases and ``[campaign]`` do not count), a digest of swarm-search's
own sources, and the version. Resume keeps a row only when all of it matches the plan.
"""

from __future__ import annotations

import functools
import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import msgspec

from sim.harness.results import RunResult
from sim.harness.runner import FAKE_EPUCK, RunSpec
from swarm_agent import __version__
from swarm_agent.config import (
    CampaignSettings,
    LabSettings,
    MissionFile,
    MissionSettings,
    load_mission,
    replace,
)
from swarm_agent.errors import SwarmSearchError

# The spec fields that change what a run does; config path, namespace and recording do not.
COMPARED = (
    "seed", "algorithm", "robots", "noise", "time_limit_s", "clock", "lease_ms",
    "case_in_file", "extra_agent_args", "backend", "faults",
)  # fmt: skip
PACKAGES = ("swarm_agent", "sim", "bridges")
NOT_PLANNED = "not in this plan"


class ResumeError(SwarmSearchError):
    """Rows of an ``--out`` folder that this plan would not have made."""


@functools.cache
def code_digest() -> str:
    """A digest of every Python source of swarm-search: any change of code changes it."""
    root = Path(__file__).resolve().parents[2]
    digest = hashlib.sha256()
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _mission_digest(mission: MissionFile, spec: RunSpec) -> str:
    """The part of a mission file that one case's runs depend on: what the spec overrides
    (seed, team, algorithm, noise, ...) is compared as spec fields instead."""
    csv = mission.source.measured_csv
    own = replace(
        mission,
        mission=MissionSettings(success_radius_m=mission.mission.success_radius_m),
        # The field's file by its content (below), not by where the checkout is.
        source=replace(mission.source, noise="clean", measured_csv=csv and Path(csv).name),
        sim=replace(mission.sim, clock="lockstep") if spec.clock else mission.sim,
        algorithms={spec.algorithm: mission.algorithms.get(spec.algorithm, {})},
        cases=[mission.case(spec.case)] if spec.case_in_file else [],
        campaign=CampaignSettings(),
        lab=mission.lab if spec.backend == FAKE_EPUCK else LabSettings(),
    )
    text = json.dumps(msgspec.to_builtins(own), sort_keys=True)  # table order does not count
    digest = hashlib.sha256(text.encode())
    if csv is not None:
        digest.update(Path(csv).read_bytes())
    return digest.hexdigest()[:16]


class Fingerprints:
    """The fingerprint of every spec of a plan, loading each mission file once."""

    def __init__(self) -> None:
        self._missions: dict[Path, MissionFile] = {}
        self._digests: dict[tuple[object, ...], str] = {}

    def of(self, spec: RunSpec) -> dict[str, str]:
        # Every run of one case, algorithm and clock shares its digest: a study of
        # thousands of runs works each out once, not once per row.
        key = (spec.config, spec.case, spec.case_in_file, spec.algorithm, bool(spec.clock),
               spec.backend == FAKE_EPUCK)  # fmt: skip
        digest = self._digests.get(key)
        if digest is None:
            mission = self._missions.get(spec.config)
            if mission is None:
                mission = self._missions[spec.config] = load_mission(spec.config)
            digest = self._digests[key] = _mission_digest(mission, spec)
        return {"mission": digest, "code": code_digest(), "version": __version__}


def changes(row: RunResult, spec: RunSpec, fingerprint: dict[str, str]) -> list[str]:
    """What differs between the row's making and ``spec`` (empty: the row stands)."""
    old = row.fingerprint
    if old is None or not row.spec:
        return ["made before runs kept a fingerprint"]
    try:
        was = RunSpec.from_dict(row.spec).to_dict()
    except (KeyError, TypeError, ValueError):
        return ["its spec cannot be read"]
    now = spec.to_dict()
    found = [f"{key} {was[key]!r} -> {now[key]!r}" for key in COMPARED if was[key] != now[key]]
    if old.get("mission") != fingerprint["mission"]:
        found.append("the mission file's settings")
    if old.get("version") != fingerprint["version"]:
        found.append(f"swarm-search {old.get('version')} -> {fingerprint['version']}")
    elif old.get("code") != fingerprint["code"]:
        found.append("swarm-search's code")
    return found


@dataclass(frozen=True)
class Resume:
    """The rows a plan keeps and what it must run."""

    kept: list[RunResult]
    todo: list[RunSpec]
    dropped: int


def resume(
    specs: Sequence[RunSpec],
    previous: Sequence[RunResult],
    fingerprints: Fingerprints,
    *,
    where: Path,
    force: bool = False,
) -> Resume:
    """Keep the rows of ``previous`` that ``specs`` would make again; the rest of the plan
    is to run. A row that differs, or that the plan does not hold, is a ``ResumeError``
    saying what changed, unless ``force``: then it is dropped and run again."""
    planned = {spec.run_id: spec for spec in specs}
    kept: list[RunResult] = []
    stale: list[tuple[str, list[str]]] = []
    for row in previous:
        spec = planned.get(row.run_id)
        if spec is None:
            stale.append((row.run_id, [NOT_PLANNED]))
            continue
        found = changes(row, spec, fingerprints.of(spec))
        if found:
            stale.append((spec.run_id, found))
        else:
            kept.append(row)
    unplanned = [run_id for run_id, found in stale if found == [NOT_PLANNED]]
    if unplanned:  # nothing to run again: --force would only lose them
        raise ResumeError(
            f"--out: {len(unplanned)} of the {len(previous)} runs in {where} are not in this "
            f"plan (e.g. {unplanned[0]}); choose a new --out (--force does not drop rows this "
            "plan cannot make again)"
        )
    if stale and not force:
        run_id, found = stale[0]
        raise ResumeError(
            f"--out: {len(stale)} of the {len(previous)} runs in {where} differ from this "
            f"plan ({run_id}: {'; '.join(found)}); choose a new --out, or --force to run "
            "them again and drop the old rows"
        )
    finished = {row.run_id for row in kept}
    return Resume(kept, [spec for spec in specs if spec.run_id not in finished], len(stale))
