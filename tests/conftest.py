"""Every test run has link keys of its own (controller/link/keys.py), made at first use in a private
directory; the processes the tests start inherit it through the environment."""

from __future__ import annotations

import os
import tempfile

from controller.link.keys import KEYS_DIR_ENV

if not os.environ.get(KEYS_DIR_ENV):
    os.environ[KEYS_DIR_ENV] = os.path.join(tempfile.mkdtemp(prefix="genu-test-keys-"), "link-keys")
