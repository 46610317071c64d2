"""docs/api.md is the map of nav_core: every public name is on it and its examples run."""

import re
from pathlib import Path

import nav_core

DOC = Path(__file__).resolve().parents[2] / "docs" / "api.md"


def test_every_public_name_of_nav_core_is_documented():
    text = DOC.read_text()
    missing = [name for name in nav_core.__all__ if f"**`{name}" not in text]
    assert missing == []


def test_the_examples_of_docs_api_md_run_in_order():
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert len(blocks) >= 10
    namespace: dict = {}
    for i, block in enumerate(blocks):
        try:
            exec(compile(block, f"docs/api.md[python block {i}]", "exec"), namespace)
        except Exception as exc:
            raise AssertionError(f"docs/api.md python block {i} failed: {exc!r}\n{block}") from exc
