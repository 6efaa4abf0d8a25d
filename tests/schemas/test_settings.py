"""Settings in one place: POLEWATCH_* variables, the same defaults for the API and every command."""
from __future__ import annotations

import pytest
from pydantic import ValidationError
from typer.testing import CliRunner

from schemas.bus import DEFAULT_ROUTER
from schemas.settings import DEFAULT_DB_URL, CommonSettings, env_name


@pytest.fixture
def clean_env(monkeypatch):
    for f in CommonSettings.model_fields:
        monkeypatch.delenv(env_name(f), raising=False)
    return monkeypatch


def test_defaults_and_variables(clean_env):
    s = CommonSettings()
    assert (s.db_url, s.router, s.api_host, s.api_port, s.log_level) == (
        DEFAULT_DB_URL, DEFAULT_ROUTER, "127.0.0.1", 8000, "info")
    clean_env.setenv("POLEWATCH_DB_URL", "postgresql+psycopg://u@h/db")
    clean_env.setenv("POLEWATCH_API_PORT", "8123")
    clean_env.setenv("POLEWATCH_LOG_LEVEL", "DEBUG")
    s = CommonSettings()
    assert (s.db_url, s.api_port, s.log_level) == ("postgresql+psycopg://u@h/db", 8123, "debug")


def test_bad_values_are_refused_with_the_field(clean_env):
    clean_env.setenv("POLEWATCH_API_PORT", "70000")
    with pytest.raises(ValidationError, match="api_port"):
        CommonSettings()
    clean_env.delenv("POLEWATCH_API_PORT")
    clean_env.setenv("POLEWATCH_LOG_LEVEL", "loud")
    with pytest.raises(ValidationError, match="log level"):
        CommonSettings()


def test_api_settings_read_the_environment_and_arguments_win(clean_env):
    from service.api.settings import Settings

    clean_env.setenv("POLEWATCH_DB_URL", "sqlite:///from-env.db")
    clean_env.setenv("POLEWATCH_STREAM_POLL_S", "0.5")
    s = Settings()
    assert s.db_url == "sqlite:///from-env.db" and s.stream_poll_s == 0.5
    assert Settings(db_url="sqlite:///arg.db").db_url == "sqlite:///arg.db"


def test_every_command_with_a_store_takes_the_url_from_the_same_variable(clean_env, tmp_path):
    from polewatch.cli import app

    url = f"sqlite:///{tmp_path / 'env.db'}"
    clean_env.setenv("POLEWATCH_DB_URL", url)
    r = CliRunner().invoke(app, ["db", "upgrade"])
    assert r.exit_code == 0, r.output
    assert str(tmp_path / "env.db") in r.output and (tmp_path / "env.db").is_file()
    # the option still wins over the variable
    r = CliRunner().invoke(app, ["db", "upgrade", "--db", f"sqlite:///{tmp_path / 'opt.db'}"])
    assert r.exit_code == 0 and (tmp_path / "opt.db").is_file()
    for cmd in (["serve"], ["worker"], ["opcua"], ["token", "create"], ["db", "classes-export"]):
        help_text = CliRunner().invoke(app, [*cmd, "--help"], terminal_width=200, env={"COLUMNS": "200"}).output
        assert "POLEWATCH_DB_URL" in help_text, cmd
    for cmd in (["serve"], ["worker"], ["edge"], ["cluster"]):
        help_text = CliRunner().invoke(app, [*cmd, "--help"], terminal_width=200, env={"COLUMNS": "200"}).output
        assert "POLEWATCH_ROUTER" in help_text, cmd
    for cmd in (["serve"], ["worker"], ["edge"], ["demo"], ["opcua"], ["router"]):
        help_text = CliRunner().invoke(app, [*cmd, "--help"], terminal_width=200, env={"COLUMNS": "200"}).output
        assert "POLEWATCH_LOG_LEVEL" in help_text, cmd


def test_a_bad_log_level_is_refused_by_the_cli(clean_env):
    from polewatch.cli import app

    r = CliRunner().invoke(app, ["--log-level", "loud", "db", "--help"])
    assert r.exit_code == 2 and "loud" in r.output
