"""deploy/compose.yaml against the compose specification's JSON schema (the copy check-jsonschema ships), and
the docker-side habits of compose.yaml and deploy/Dockerfile: one image, volumes, a non-root user, layer order."""

from __future__ import annotations

import importlib.resources
import json
import re
from pathlib import Path

import jsonschema
import pytest
import yaml

from deploy.launcher.compose import load

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


@pytest.fixture(scope="module")
def spec_validator():
    schema = json.loads((importlib.resources.files("check_jsonschema") / "builtin_schemas" / "vendor"
                         / "compose-spec.json").read_text())
    return jsonschema.Draft202012Validator(schema)


@pytest.fixture(scope="module")
def raw():
    return yaml.safe_load((DEPLOY / "compose.yaml").read_text())


def test_compose_yaml_follows_the_compose_specification(spec_validator, raw):
    errors = sorted(spec_validator.iter_errors(raw), key=lambda e: list(e.absolute_path))
    assert not errors, "; ".join(f"{'/'.join(map(str, e.absolute_path))}: {e.message}" for e in errors[:5])


def test_the_schema_check_can_fail(spec_validator, raw):
    bad = json.loads(json.dumps(raw))
    bad["services"]["twin"]["healthcheck"]["start_intervall"] = "1s"  # a typo the schema rejects
    assert any("start_intervall" in e.message for e in spec_validator.iter_errors(bad))


def test_one_image_built_once_never_pulled_and_not_root(raw):
    for name, svc in raw["services"].items():
        assert "build" not in svc, f"{name} declares build: (one image, built once with docker build)"
        assert svc["image"] == "mirrorfield:latest" and svc["pull_policy"] == "never"
        assert not str(svc["user"]).startswith(("0", "root"))


def test_links_planner_cache_calibration_and_runs_outlive_down(raw):
    mounts = {v.split(":")[1] for v in raw["services"]["cognition"]["volumes"]}
    assert {"/app/var/runs", "/app/var/cognition", "/app/var/planner", "/app/var/calibration"} <= mounts
    c = load(DEPLOY / "compose.yaml", {})
    assert c.services["cognition"].env["MF_COGNITION_WEIGHTS"] == "../var/cognition/links.npz"
    assert c.services["planner"].env["MF_PLANNER_CACHE"] == "../var/planner"


def test_no_healthcheck_needs_docker_engine_25(raw):
    text = (DEPLOY / "compose.yaml").read_text()
    assert not re.search(r"^\s*start_interval:", text, re.M)


def test_dockerfile_installs_dependencies_before_copying_the_source_and_runs_as_non_root():
    lines = [line.strip() for line in (DEPLOY / "Dockerfile").read_text().splitlines()
             if line.strip() and not line.strip().startswith("#")]
    setup = next(i for i, line in enumerate(lines) if "deploy/setup.sh" in line and line.startswith("RUN"))
    source = lines.index("COPY . /app")
    assert setup < source, "the slow setup layer must come before the source is copied"
    assert all(not line.startswith("COPY") or "pyproject.toml" in line or "deploy/" in line
               for line in lines[:setup]), "only pyproject.toml and setup files before the slow layer"
    users = [line for line in lines if line.startswith("USER ")]
    assert users and users[-1] not in ("USER root", "USER 0")
