"""docs/service.md documents every setting."""
from service_helpers import REPO


def test_docs_list_every_setting():
    from jobstore.settings import Settings
    doc = (REPO / "docs" / "service.md").read_text()
    missing = [n for n in Settings.model_fields if f"`SHAPE_TRANSFER_{n.upper()}`" not in doc]
    assert not missing, f"docs/service.md lacks settings {missing}"
