"""docs/api.md is the API reference generated from the current docstrings."""

from benchmarks import api_docs


def test_api_reference__is_up_to_date():
    assert api_docs.OUT.read_text() == api_docs.render(), (
        "docs/api.md is stale: regenerate it with `python -m benchmarks.api_docs`"
    )
