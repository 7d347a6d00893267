"""Write the Avatar's OpenAPI schema to docs/openapi.json (run by `make docs`).

The schema is the one ``avatar-server`` serves at ``/openapi.json``: ``server.main.create_app``
with the default settings, ``config/virtual.toml`` (the routes and their models do not depend on
the mode). tests/test_docs.py checks that the committed file is what this writes.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TARGET = REPO / "docs" / "openapi.json"
SETTINGS = REPO / "config" / "virtual.toml"


def render() -> str:
    """The schema as the text the file holds: indented JSON, keys in FastAPI's order."""
    from protocol.settings import load_settings
    from server.main import create_app

    app = create_app(load_settings(SETTINGS), token=None)
    return json.dumps(app.openapi(), indent=2, ensure_ascii=False) + "\n"


def main() -> int:
    TARGET.write_text(render(), encoding="utf-8")
    print(f"wrote {TARGET.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
