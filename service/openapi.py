"""The committed OpenAPI document: ``python -m service.openapi`` rewrites openapi/openapi.json from the app.

``--check`` exits 1 if the committed file differs (tests/service/test_service_openapi.py checks the same).
"""
import argparse
import json
import sys
from pathlib import Path

from jobstore.settings import Settings
from service.app import create_app

PATH = Path(__file__).resolve().parents[1] / "openapi" / "openapi.json"


def document() -> str:
    """The OpenAPI schema of an app with API keys (how a deployment on a network runs), as the committed
    file's text; without keys the app serves the same less its security (service.app)."""
    return json.dumps(create_app(Settings(api_keys=["documented"])).openapi(), indent=2, ensure_ascii=False) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m service.openapi", description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare instead of writing")
    args = parser.parse_args(argv)
    text = document()
    if args.check:
        same = PATH.exists() and PATH.read_text() == text
        print(f"{PATH}: {'up to date' if same else 'differs from the app: run make openapi'}")
        return 0 if same else 1
    PATH.write_text(text)
    print(f"wrote {PATH}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
