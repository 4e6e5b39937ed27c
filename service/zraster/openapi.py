"""Print the service's OpenAPI document: python -m zraster.openapi > openapi/openapi.json"""

from __future__ import annotations

import json

from .app import Settings, create_app


def document() -> str:
    return json.dumps(create_app(Settings()).openapi(), indent=2, sort_keys=True) + "\n"


if __name__ == "__main__":
    print(document(), end="")
