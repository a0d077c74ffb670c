"""Every Zenoh configuration shipped in deploy/ parses, so none goes stale."""

from __future__ import annotations

from pathlib import Path

import pytest
import zenoh

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
CONFIGS = sorted(DEPLOY.glob("*.json5"))


def test_there_is_a_lan_configuration() -> None:
    assert DEPLOY / "zenoh-peer-lan.json5" in CONFIGS


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_zenoh_configuration_parses(path: Path) -> None:
    conf = zenoh.Config.from_file(str(path))
    assert '"peer"' in conf.get_json("mode")
