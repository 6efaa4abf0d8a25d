"""schemas.optional: a missing optional package fails with the extra to install."""
from __future__ import annotations

import pytest

from schemas.optional import EXTRAS, MissingExtra, require


def test_require_returns_the_module_when_installed():
    assert require("json.decoder").__name__ == "json.decoder"


def test_a_missing_package_names_its_extra():
    EXTRAS["polewatch_no_such_pkg"] = "replay"
    try:
        with pytest.raises(MissingExtra, match=r"polewatch\[replay\]") as err:
            require("polewatch_no_such_pkg.sub")
        assert err.value.name == "polewatch_no_such_pkg"
        assert isinstance(err.value, ModuleNotFoundError)
    finally:
        del EXTRAS["polewatch_no_such_pkg"]


def test_an_explicit_extra_wins():
    with pytest.raises(MissingExtra, match=r"polewatch\[api\]"):
        require("polewatch_no_such_pkg", "api")


def test_a_broken_import_inside_an_installed_package_is_not_masked(tmp_path, monkeypatch):
    (tmp_path / "pw_half_installed").mkdir()
    (tmp_path / "pw_half_installed" / "__init__.py").write_text("import pw_dependency_that_is_missing\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ModuleNotFoundError) as err:
        require("pw_half_installed", "plots")
    assert not isinstance(err.value, MissingExtra)
    assert err.value.name == "pw_dependency_that_is_missing"
