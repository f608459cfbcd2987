"""Every python block of the concept pages in docs/ runs as written."""

import re
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[2] / "docs"
PAGES = ("model", "infer", "plan", "act", "learn", "from-pymdp")


@pytest.mark.parametrize("page", PAGES)
def test_page__examples_run(page, capsys):
    text = (DOCS / f"{page}.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, f"{page}.md has no python example"
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, f"docs/{page}.md", "exec"), namespace)
    assert capsys.readouterr().out  # the examples print what they show
