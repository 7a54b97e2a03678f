"""Every project path that a doc, docstring or script names is a file a user can open.

Covers the scripts/, docs/, baselines/specs/ and sweeps/spaces/ paths written in the Markdown docs and in the
project's Python, shell and YAML sources. Committed result records (JSON, StableHLO) keep the command lines
they ran with and are not checked.
"""
import pathlib
import re
import subprocess

ROOT = pathlib.Path(__file__).resolve().parents[1]
# A path as docs write it: a known top folder, then path characters, ending in a file suffix or a slash.
PATH_PATTERN = re.compile(r"(?<![\w/.-])((?:scripts|baselines/specs|sweeps/spaces)/[\w./-]*\w\.(?:py|sh|json|yaml))\b")
SOURCE_SUFFIXES = (".md", ".py", ".sh", ".yaml", ".yml", ".toml")


def _tracked_sources():
    listed = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    for name in listed.splitlines():
        # Generated report folders quote the commands of their own time, like the JSON records.
        if name.endswith(SOURCE_SUFFIXES) and not name.startswith(("state/", "docs/report")):
            yield name


def test_every_named_script_spec_and_space_exists():
    missing = []
    for name in _tracked_sources():
        text = (ROOT / name).read_text(errors="replace")
        for match in PATH_PATTERN.finditer(text):
            path = match.group(1)
            placeholder = "*" in path or "<" in path or re.search(r"[A-Z]{3,}", path)  # bench_NAME.py, <label>
            if not placeholder and not (ROOT / path).exists():
                missing.append(f"{name}: {path}")
    assert not missing, "paths named but absent:\n" + "\n".join(sorted(set(missing)))
