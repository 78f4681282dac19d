"""Print the backend's OpenAPI schema (used by `npm run gen:api`; needs no running server)."""

import json
import sys
import tempfile
from pathlib import Path

from backend.app import create_app
from backend.settings import BackendSettings

with tempfile.TemporaryDirectory() as tmp:
    app = create_app(BackendSettings(db_path=Path(tmp) / "schema.sqlite"))
    schema = app.openapi()
    app.state.services.store.close()
json.dump(schema, sys.stdout, indent=1, ensure_ascii=False)
print()
