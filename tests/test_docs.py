"""The docs in the repository stay true of the code: every MF_* variable the code reads is in
docs/configuration.md (and nothing else is), every CLI verb is in docs/cli.md, README links the docs,
and `mirrorfield --version` is the installed distribution's."""

import re
import subprocess
import sys
from importlib import metadata
from pathlib import Path

from services import cli

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
SOURCES = ("bus", "cognition", "planner", "twin", "services", "deploy")
VARIABLE = re.compile(r"\bMF_[A-Z0-9_]+")


def variables_in_code() -> dict[str, set[str]]:
    """MF_* names in the packages' source (Python, the compose file, the set-up script) -> where.
    A name ending in '_' is a prefix (e.g. a filter on MF_ZENOH_*), not a variable."""
    found: dict[str, set[str]] = {}
    for package in SOURCES:
        for path in (REPO / package).rglob("*"):
            if path.suffix not in (".py", ".yaml", ".sh") or "__pycache__" in path.parts:
                continue
            for name in VARIABLE.findall(path.read_text(errors="replace")):
                if not name.endswith("_"):
                    found.setdefault(name, set()).add(str(path.relative_to(REPO)))
    return found


def variables_in_table() -> set[str]:
    text = (DOCS / "configuration.md").read_text()
    return set(re.findall(r"^\| `(MF_[A-Z0-9_]+)` \|", text, flags=re.MULTILINE))


def test_configuration_table_lists_exactly_the_variables_the_code_reads():
    code, table = variables_in_code(), variables_in_table()
    missing = {name: sorted(code[name]) for name in sorted(set(code) - table)}
    stale = sorted(table - set(code))
    assert not missing, f"add to docs/configuration.md: {missing}"
    assert not stale, f"docs/configuration.md lists variables no code reads: {stale}"


def test_the_scan_finds_variables_and_skips_prefixes():
    code = variables_in_code()
    assert {"MF_CELL", "MF_ZENOH_MODE", "MF_TWIN_PACED", "MF_RERUN_URL"} <= set(code)
    assert not any(name.endswith("_") for name in code)
    assert "bus/config.py" in code["MF_ZENOH_MODE"]


def test_cli_doc_describes_every_verb():
    text = (DOCS / "cli.md").read_text()
    missing = [verb for verb in cli.COMMANDS if f"mirrorfield {verb}" not in text]
    assert not missing, f"docs/cli.md does not describe: {missing}"


def test_readme_links_every_doc_and_the_links_resolve():
    readme = (REPO / "README.md").read_text()
    for name in ("architecture.md", "model.md", "cli.md", "configuration.md"):
        assert (DOCS / name).is_file(), name
        assert f"(docs/{name})" in readme, f"README.md does not link docs/{name}"
    for target in re.findall(r"\]\(((?:docs|\.\./)[^)#]*)", readme):
        assert (REPO / target).exists(), f"README.md links {target}, which does not exist"


def test_version_is_the_installed_distributions():
    out = subprocess.run([sys.executable, "-m", "services.cli", "--version"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == f"mirrorfield {metadata.version('mirrorfield')}"
