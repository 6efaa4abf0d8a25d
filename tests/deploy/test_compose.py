"""docker-compose.yml and the Dockerfiles, checked without a Docker daemon."""
from __future__ import annotations

import json
import re
import tomllib
from importlib import resources
from pathlib import Path

import jsonschema
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def test_compose_file_follows_the_compose_specification(compose):
    schema_file = resources.files("check_jsonschema.builtin_schemas.vendor") / "compose-spec.json"
    schema = json.loads(schema_file.read_text())
    jsonschema.validate(compose, schema)


def test_compose_has_the_plant_topology(compose):
    services = compose["services"]
    assert services["zenoh"]["image"].startswith("eclipse/zenoh")
    assert services["postgres"]["image"].startswith("postgres")
    workers = {n: s for n, s in services.items() if s.get("build", {}).get("dockerfile") == "docker/Dockerfile.worker"}
    assert len(workers) >= 2
    shards = [s["command"][s["command"].index("--keys") + 1] for s in workers.values()]
    assert len(set(shards)) == len(shards), "workers must serve disjoint slices"
    assert any(s.get("build", {}).get("dockerfile") == "docker/Dockerfile.edge" for s in services.values())


def test_published_ports_are_loopback_only(compose):
    for name, svc in compose["services"].items():
        for port in svc.get("ports", []):
            assert str(port).startswith("127.0.0.1:"), f"{name} publishes {port} beyond loopback"


IMAGE_EXTRAS = {"api": {"api"}, "worker": set(), "edge": {"replay"}, "diagnoser": set()}


def test_dockerfiles_install_the_project_like_make():
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    packages = {p.rstrip("*") for p in pyproject["tool"]["setuptools"]["packages"]["find"]["include"]}
    extras = set(pyproject["project"]["optional-dependencies"])
    makefile = (ROOT / "Makefile").read_text()
    assert "pip install -q -c $(CONSTRAINTS) -e '.[$(EXTRAS)]'" in makefile
    made = set(re.search(r"^EXTRAS\s*:=\s*(\S+)$", makefile, flags=re.M).group(1).split(","))
    assert made == extras, f"make venv installs {made}, pyproject has {extras}"
    for role in IMAGE_EXTRAS:
        text = (ROOT / "docker" / f"Dockerfile.{role}").read_text()
        copied = set(re.findall(r"^COPY (\w+) \./\1$", text, flags=re.M))
        assert copied == packages, f"Dockerfile.{role} copies {copied}, pyproject packages {packages}"
        assert re.search(r"^COPY .*constraints\.txt", text, flags=re.M), f"Dockerfile.{role} lacks constraints.txt"
        install = re.search(r"pip install --no-cache-dir -c constraints\.txt '\.(?:\[([\w,]*)\])?'", text)
        assert install, f"Dockerfile.{role} does not install the project with the constraints"
        image_extras = set(filter(None, (install.group(1) or "").split(",")))
        assert image_extras == IMAGE_EXTRAS[role], f"Dockerfile.{role} installs extras {image_extras}"
        entry = json.loads(re.search(r"^ENTRYPOINT (.+)$", text, flags=re.M).group(1))
        assert entry[0] == "polewatch"


def test_optional_packages_are_not_core_dependencies():
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    core = {re.split(r"[\[<>=!~ ;]", d, maxsplit=1)[0].lower() for d in pyproject["project"]["dependencies"]}
    for pkg in ("asyncua", "matplotlib", "nptdms", "pyarrow", "scikit-learn"):
        assert pkg not in core, f"{pkg} is a core dependency"


def test_constraints_pin_every_package_exactly():
    lines = [ln for ln in (ROOT / "constraints.txt").read_text().splitlines() if ln and not ln.startswith("#")]
    assert lines and all(re.fullmatch(r"[A-Za-z0-9_.\-]+==[\w.+!\-]+", ln) for ln in lines), lines[:5]
    names = {ln.split("==")[0].lower().replace("_", "-") for ln in lines}
    assert "polewatch" not in names
    assert {"numpy", "eclipse-zenoh", "sqlalchemy", "pydantic", "asyncua", "ruff"} <= names


def test_settings_come_from_the_environment_and_no_secret_is_in_argv(compose):
    from schemas.settings import CommonSettings, env_name

    known = {env_name(f) for f in CommonSettings.model_fields}
    for name, svc in compose["services"].items():
        if "build" not in svc:
            continue
        env = svc.get("environment", {})
        if svc["build"]["dockerfile"] == "docker/Dockerfile.edge":
            assert "POLEWATCH_DB_URL" not in env, f"{name}: an edge agent has no business with the store"
        else:
            assert env.get("POLEWATCH_DB_URL", "").startswith("postgresql+psycopg://"), name
        assert set(k for k in env if k.startswith("POLEWATCH_")) <= known, f"{name}: unknown setting in {env}"
        argv = " ".join(svc.get("command", []))
        assert "--db" not in argv and "postgresql" not in argv and "PASSWORD" not in argv, f"{name} argv: {argv}"
    pg = compose["services"]["postgres"]["environment"]["POSTGRES_PASSWORD"]
    assert pg.startswith("${POLEWATCH_PG_PASSWORD:?"), "the database password must come from the operator's environment"


def test_compose_commands_are_real_cli_commands(compose):
    from typer.testing import CliRunner

    from polewatch.cli import app

    runner = CliRunner()
    for role in IMAGE_EXTRAS:
        text = (ROOT / "docker" / f"Dockerfile.{role}").read_text()
        entry = json.loads(re.search(r"^ENTRYPOINT (.+)$", text, flags=re.M).group(1))
        # rich wraps and truncates help at the console width (80 in a runner): a wide one, so an
        # option's env var is never cut off by a long option name beside it
        result = runner.invoke(app, entry[1:2] + ["--help"], terminal_width=200, env={"COLUMNS": "200"})
        assert result.exit_code == 0, f"`polewatch {entry[1]}` missing: {result.output}"
        for svc in compose["services"].values():
            if svc.get("build", {}).get("dockerfile") == f"docker/Dockerfile.{role}":
                for opt in (c for c in svc.get("command", []) if c.startswith("--")):
                    assert opt in result.output, f"`polewatch {entry[1]}` has no option {opt}"
                for var in svc.get("environment", {}):
                    if var in ("POLEWATCH_DB_URL", "POLEWATCH_ROUTER", "POLEWATCH_LOG_LEVEL"):
                        assert var in result.output, f"`polewatch {entry[1]}` does not read {var}"
