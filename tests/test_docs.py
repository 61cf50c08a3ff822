"""docs/ against the code: cited docs and sections exist, case keys are documented, examples load.

The code, the templates, the generated files and the README cite ``method.md §3``,
``contract.md`` and friends; these tests fail when a citation points at nothing, when the case
loader accepts a key that docs/case-format.md does not describe (or the doc describes a key the
loader rejects), and when an example case file in the doc stops loading. They search for what
they check (the case schema in all of darcgen/, the loader by name) so that moving modules
around does not break them.
"""

from __future__ import annotations

import ast
import importlib
import re
import shutil
import subprocess
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from darcgen.exceptions import DarcgenError

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PACKAGE = ROOT / "darcgen"
METHOD = DOCS / "method.md"
CASE_FORMAT = DOCS / "case-format.md"

#: A cited doc: one of the four by its bare name, or any docs/<file>.md.
_DOC_REF = re.compile(
    r"(?<![\w/-])(?:docs/)?((?:method|contract|case-format|gains)\.md)\b"
    r"|(?<![\w/-])docs/([\w.-]+\.md)\b"
)
#: "method.md §3", "method.md section 5.1", "method.md §2-§3" (a range cites both ends).
_SECTION_REF = re.compile(
    r"method\.md,?\s+(?:§\s?|sections?\s+)(\d+(?:\.\d+)?)"
    r"(?:\s*(?:-|–|to|and)\s*(?:§\s?)?(\d+(?:\.\d+)?))?"
)
#: A numbered heading of method.md: "## 3. Backstepping", "### 5.2 z-system identity".
_HEADING = re.compile(r"^#{1,4}\s+(?:§\s?)?(\d+(?:\.\d+)*)[.\s]", re.MULTILINE)
#: A table's section of case-format.md: a heading that names it as `[table]`.
_TABLE_HEADING = re.compile(r"^#{2,4}\s.*?`\[(\w+)\]`", re.MULTILINE)
#: A key's row in a table section: the first cell is the key in backticks.
_KEY_ROW = re.compile(r"^\|\s*`(\w+)`", re.MULTILINE)
_TOML_BLOCK = re.compile(r"^```toml\n(.*?)^```", re.MULTILINE | re.DOTALL)
_FILE_MARK = re.compile(r"<!--\s*file:\s*(\S+)\s*-->\s*$")
_SKIP_DIRS = {".git", "__pycache__", "out", ".venv", "build", "dist"}


def _text_files() -> list[Path]:
    """Every file of the repository (tracked or not ignored) that is UTF-8 text."""
    try:
        listing = subprocess.run(
            ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
            cwd=ROOT, capture_output=True, check=True, text=True,
        ).stdout  # fmt: skip
        paths = [ROOT / p for p in listing.split("\0") if p]
    except (OSError, subprocess.CalledProcessError):
        paths = [p for p in ROOT.rglob("*")
                 if not _SKIP_DIRS & set(p.relative_to(ROOT).parts)]  # fmt: skip
    out = []
    for path in paths:
        if not path.is_file():
            continue
        data = path.read_bytes()
        if b"\0" in data:
            continue
        try:
            data.decode("utf-8")
        except UnicodeDecodeError:
            continue
        out.append(path)
    return out


def _citations(pattern: re.Pattern[str]) -> list[tuple[str, re.Match[str]]]:
    return [(str(path.relative_to(ROOT)), match) for path in _text_files()
            for match in pattern.finditer(path.read_text("utf-8"))]  # fmt: skip


# -- (1) and (2): citations ----------------------------------------------------------------------


def test_every_cited_doc_exists():
    cited: dict[str, set[str]] = {}
    for where, match in _citations(_DOC_REF):
        cited.setdefault(match.group(1) or match.group(2), set()).add(where)
    assert {"method.md", "contract.md"} <= set(cited), "the search found no citations at all"
    missing = {name: sorted(files) for name, files in cited.items()
               if not (DOCS / name).is_file()}  # fmt: skip
    assert not missing, f"cited but not in docs/: {missing}"


def _section_numbers(text: str) -> set[str]:
    return set(_HEADING.findall(text))


def test_every_cited_method_section_is_a_heading():
    headings = _section_numbers(METHOD.read_text("utf-8"))
    for number in ("1", "2", "3", "4", "5", "6", "7"):  # the reference's numbering, kept
        assert number in headings, f"docs/method.md has no section {number}"
    cited: dict[str, set[str]] = {}
    for where, match in _citations(_SECTION_REF):
        first, last = match.group(1), match.group(2)
        numbers = {first} | ({last} if last else set())
        if last and first.isdigit() and last.isdigit():
            numbers |= {str(i) for i in range(int(first), int(last) + 1)}
        for number in numbers:
            cited.setdefault(number, set()).add(where)
    assert len(cited) >= 5, f"the search found too few section citations: {sorted(cited)}"
    missing = {n: sorted(files) for n, files in cited.items() if n not in headings}
    assert not missing, f"method.md sections cited but not headings of docs/method.md: {missing}"


def test_section_pattern_reads_ranges_and_subsections():
    """The citation pattern itself: a range cites both ends, a subsection keeps its number."""
    text = "see method.md §2-§3, method.md section 5.1 and method.md\n§6."
    found = [(m.group(1), m.group(2)) for m in _SECTION_REF.finditer(text)]
    assert found == [("2", "3"), ("5.1", None), ("6", None)]


# -- (3): case-file keys -------------------------------------------------------------------------


def code_schema() -> dict[str, set[str]]:
    """{table: accepted keys}: the loader's own schema (darcgen.cases.schema) as it runs, some of
    its sets built from shared constants ([gains] from cases.model.GAIN_KEYS, which
    gain_parameters reads too); and it is the one dict in darcgen/ that maps the case file's
    table names ("plant", "gains", "simulation", ...) to keys."""
    from darcgen.cases.schema import _SCHEMA

    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text("utf-8"))):
            if isinstance(node, ast.Dict) and None not in node.keys:
                keys = {k.value for k in node.keys if isinstance(k, ast.Constant)}
                if {"plant", "gains", "simulation"} <= keys:
                    found.append(path)
    assert found == [PACKAGE / "cases" / "schema.py"], (
        "expected exactly one case schema (a dict of table name -> set of keys) in darcgen/, "
        f"found {[str(p.relative_to(ROOT)) for p in found]}"
    )
    return {table: set(keys) for table, keys in _SCHEMA.items()}


def doc_schema() -> dict[str, set[str]]:
    """{table: keys} as docs/case-format.md documents them (a section per table, a row per key)."""
    text = CASE_FORMAT.read_text("utf-8")
    marks = list(_TABLE_HEADING.finditer(text))
    out: dict[str, set[str]] = {}
    for mark, following in zip(marks, marks[1:] + [None], strict=True):
        end = following.start() if following else len(text)
        section = text[mark.end() : end]
        # stop at the next heading of the same or a higher level that is not a table
        level = len(mark.group(0)) - len(mark.group(0).lstrip("#"))
        stop = re.search(rf"^#{{1,{level}}}\s", section, re.MULTILINE)
        section = section[: stop.start()] if stop else section
        out.setdefault(mark.group(1), set()).update(_KEY_ROW.findall(section))
    return out


def case_loader() -> Callable[[Path], Any]:
    """darcgen's case loader (``load(path) -> Case``), wherever it lives."""
    for module in ("darcgen.cases", "darcgen.case", "darcgen.cases.schema", "darcgen"):
        try:
            found = importlib.import_module(module)
        except ImportError:
            continue
        for attr in ("load", "load_case"):
            fn = getattr(found, attr, None)
            if callable(fn):
                return fn
    raise AssertionError("cannot find darcgen's case loader (load(path))")


def _probe_base() -> str:
    """The first complete example of docs/case-format.md that extends nothing: a valid case
    that the key probes add one key to (test_case_format_complete_examples_load_and_build
    checks that it loads)."""
    for _, text in _toml_blocks():
        head = tomllib.loads(text).get("case")
        if head is not None and "extends" not in head:
            return text
    raise AssertionError("docs/case-format.md has no complete example without extends")


def _probe(tmp_path: Path, base: str, table: str, key: str) -> str:
    """The loader's message for ``base`` with ``key = 0`` added to ``[table]`` ("" if none)."""
    header = f"[{table}]\n"
    if header in base:
        text = base.replace(header, f"{header}{key} = 0\n", 1)
    else:
        text = f"{base}\n{header}{key} = 0\n"
    path = tmp_path / "probe.toml"
    path.write_text(text, encoding="utf-8")
    try:
        case_loader()(path)
    except DarcgenError as exc:
        return str(exc)
    return ""


def test_every_case_key_the_loader_accepts_is_documented():
    code, doc = code_schema(), doc_schema()
    assert len(code) >= 10 and sum(map(len, code.values())) >= 40, code
    assert set(doc) == set(code), (
        f"tables: only in the code {sorted(set(code) - set(doc))}, "
        f"only in docs/case-format.md {sorted(set(doc) - set(code))}"
    )
    undocumented = {t: sorted(keys - doc[t]) for t, keys in code.items() if keys - doc[t]}
    assert not undocumented, f"accepted by the loader, not in docs/case-format.md: {undocumented}"


def test_every_documented_case_key_is_accepted(tmp_path):
    text = _probe_base()
    tmp_path.joinpath("probe.toml").write_text(text, encoding="utf-8")
    case_loader()(tmp_path / "probe.toml")  # the base itself is valid
    assert "unknown key" in _probe(tmp_path, text, "gains", "not_a_key_at_all")  # it can fail
    base = tomllib.loads(text)
    rejected = {}
    for table, keys in doc_schema().items():
        for key in sorted(keys):
            if key in base.get(table, {}):
                continue  # in the valid base already
            message = _probe(tmp_path, text, table, key)
            if "unknown key" in message:
                rejected[f"[{table}].{key}"] = message
    assert not rejected, f"documented keys the loader rejects: {rejected}"


# -- (4): example case files ---------------------------------------------------------------------


def _toml_blocks() -> list[tuple[str | None, str]]:
    """(file mark or None, text) of every ```toml block of docs/case-format.md."""
    text = CASE_FORMAT.read_text("utf-8")
    out = []
    for match in _TOML_BLOCK.finditer(text):
        before = text[: match.start()].rstrip("\n").rsplit("\n", 1)[-1]
        mark = _FILE_MARK.search(before)
        out.append((mark.group(1) if mark else None, match.group(1)))
    return out


def _repo_file(name: str) -> Path:
    """``name`` as a path in the repository, else the one file of that base name in darcgen/
    or, failing that, in the repository (so a file that moved is still found)."""
    path = ROOT / name
    if path.is_file():
        return path
    for where in (PACKAGE, ROOT):
        hits = [p for p in where.rglob(Path(name).name)
                if not _SKIP_DIRS & set(p.relative_to(ROOT).parts)]  # fmt: skip
        if len(hits) == 1:
            return hits[0]
    raise AssertionError(f"cannot find {name} in the repository")


def test_case_format_examples_are_valid_toml():
    blocks = _toml_blocks()
    assert len(blocks) >= 4, "docs/case-format.md should show complete example files"
    for mark, text in blocks:
        try:
            tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            pytest.fail(f"a ```toml block ({mark or text.splitlines()[0]!r}) is not TOML: {exc}")


def test_case_format_marked_examples_equal_the_shipped_files():
    marked = [(mark, text) for mark, text in _toml_blocks() if mark]
    assert marked, "docs/case-format.md marks no block as a shipped file (<!-- file: ... -->)"
    for mark, text in marked:
        assert _repo_file(mark).read_text("utf-8") == text, f"{mark} differs from its copy"


def test_case_format_complete_examples_load_and_build(tmp_path):
    """Every block with a [case] table is a complete file: it loads and builds (its extends
    base is looked up in the repository)."""
    complete = 0
    for index, (mark, text) in enumerate(_toml_blocks()):
        data = tomllib.loads(text)
        if "case" not in data:
            continue  # a fragment
        base = data["case"].get("extends")
        if base:  # relative to the shipped file the block copies, else found by name
            source = _repo_file(mark).parent / base if mark else _repo_file(base)
            shutil.copy(source, tmp_path / base)
        path = tmp_path / (Path(mark).name if mark else f"example{index}.toml")
        path.write_text(text, encoding="utf-8")
        try:
            model = case_loader()(path).build()
        except DarcgenError as exc:
            pytest.fail(f"example {mark or index} of docs/case-format.md does not load: {exc}")
        assert model.P.shape == (model.shape.np,)
        complete += 1
    assert complete >= 3, "docs/case-format.md should show complete example files"
