"""README and docs/safety.md say what the link trusts, with the names the code uses (issue 15).

The trust is the key directory's file permissions: both documents must name the directory's
variable and default as controller/link/keys.py has them, and the compose volume the services share.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from controller.link import keys

ROOT = Path(__file__).resolve().parent.parent


def _compose_key_volume() -> str:
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    mounts = {
        str(volume).split(":", 1)[0]
        for service in compose["services"].values()
        for volume in service.get("volumes", [])
        if str(volume).endswith(":/keys")
    }
    assert len(mounts) == 1, mounts
    return mounts.pop()


def test_readme_and_safety_say_what_the_link_trusts_with_the_codes_names() -> None:
    volume = _compose_key_volume()
    for name in ("README.md", "docs/safety.md"):
        text = (ROOT / name).read_text()
        assert "what the link trusts" in text.lower(), name
        assert keys.KEYS_DIR_ENV in text, f"{name} does not name {keys.KEYS_DIR_ENV}"
        assert str(keys.DEFAULT_KEYS_DIR) in text, f"{name} does not name {keys.DEFAULT_KEYS_DIR}"
        assert "0700" in text, f"{name} does not say the directory's mode"
        assert volume in text, f"{name} does not name the compose volume {volume}"
