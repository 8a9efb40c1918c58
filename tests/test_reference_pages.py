"""docs/reference/ has one page per style of the plugin, in LAMMPS's own layout, and every
keyword its C++ source accepts (each string it compares an argument with) is on its page."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = {
    "fix_selfprop.cpp": ("fix_selfprop.md", "fix ID group-ID selfprop"),
    "fix_selfprop_walls.cpp": ("fix_selfprop_walls.md", "fix ID group-ID selfprop/walls"),
    "compute_selfprop_contacts.cpp": ("compute_selfprop_contacts.md", "compute ID group-ID selfprop/contacts"),
    "fix_gear3.cpp": ("fix_gear3.md", "fix ID group-ID gear3"),
}
SECTIONS = ["Syntax", "Examples", "Description", "Restart, fix_modify, output, run start/stop, minimize info",
            "Restrictions", "Related commands", "Default"]
#: every keyword and keyword value the sources compare an argument with: strcmp(arg..., "kw") or strcmp(key, "kw")
_COMPARED = re.compile(r'strcmp\((?:arg\[[^\]]*\]|key),\s*"([^"]+)"\)')


def keywords(source: str) -> set[str]:
    return set(_COMPARED.findall(source))


def test_every_plugin_source_has_a_page() -> None:
    styles = sorted(p.name for p in (ROOT / "fix_selfprop").glob("*.cpp") if p.name != "selfpropplugin.cpp")
    assert styles == sorted(PAGES)
    registered = re.findall(r'plugin\.name = "([^"]+)"', (ROOT / "fix_selfprop" / "selfpropplugin.cpp").read_text())
    assert sorted(registered) == sorted(syntax.split()[-1] for _, syntax in PAGES.values())


@pytest.mark.parametrize("cpp", sorted(PAGES))
def test_the_page_follows_lammps_layout(cpp: str) -> None:
    page, syntax = PAGES[cpp]
    text = (ROOT / "docs" / "reference" / page).read_text()
    headings = re.findall(r"^## (.+)$", text, re.MULTILINE)
    assert headings == SECTIONS
    assert text.startswith(f"# {syntax.split()[0]} {syntax.split()[-1]} command\n")
    assert syntax in text


@pytest.mark.parametrize("cpp", sorted(PAGES))
def test_every_keyword_the_source_accepts_is_on_its_page(cpp: str) -> None:
    page, _ = PAGES[cpp]
    source = (ROOT / "fix_selfprop" / cpp).read_text()
    text = (ROOT / "docs" / "reference" / page).read_text()
    syntax = text.split("## Syntax", 1)[1].split("## Examples", 1)[0]
    found = keywords(source)
    missing = sorted(k for k in found if not re.search(rf"(?<![\w/]){re.escape(k)}(?![\w/])", syntax))
    assert not missing, f"{page} does not name {missing}"
    # the source's own list of its keywords (its error message) agrees with what it compares
    known = re.search(r"\(known: ([^)]*)\)", source)
    if known:
        assert set(known.group(1).split(", ")) <= found


def test_the_sources_accept_what_the_pages_were_written_for() -> None:
    """Pins the parsed sets, so a keyword added to the C++ shows up here and on its page."""
    src = ROOT / "fix_selfprop"
    assert keywords((src / "fix_selfprop.cpp").read_text()) == {"vmin", "rest", "none", "random", "noise", "seed",
                                                                 "density", "rc", "every"}
    assert keywords((src / "fix_selfprop_walls.cpp").read_text()) == {"kn", "gamman", "gammat", "xmu", "x", "y"}
    assert keywords((src / "compute_selfprop_contacts.cpp").read_text()) == {"kn", "gamman", "gammat", "wall"}
    assert keywords((src / "fix_gear3.cpp").read_text()) == set()
