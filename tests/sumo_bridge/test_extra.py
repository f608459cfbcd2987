"""The application's packages name the traffic extra when its modules are missing."""

import pytest

from sumo_bridge.extra import require_extra


def test_require_extra__names_the_package_the_extra_and_each_missing_module():
    message = (
        r"pkg needs the traffic extra: pip install 'aifjax\[traffic\]' "
        r"\(missing: no_such_a, no_such_b\)"
    )
    with pytest.raises(ImportError, match=message):
        require_extra("pkg", ("numpy", "no_such_a", "no_such_b"))


def test_require_extra__silent_when_everything_is_installed():
    require_extra("pkg", ("numpy", "msgspec", "libsumo"))
