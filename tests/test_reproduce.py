"""``slc reproduce`` end to end at the tiny configuration (~20 s): the report has every section,
every number in its tables is finite, and every image it links exists."""
import math
import os
import re

import pytest

from slc import cli
from slc.commands import reproduce

NUMBER = re.compile(r"-?\d[\d,]*(?:\.\d+)?(?:e[+-]?\d+)?", re.I)
NONFINITE = re.compile(r"\b(?:nan|inf|infinity)\b", re.I)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    assert cli.main(["reproduce", "--tiny", "--out", str(out)]) == 0
    return out, (out / "report.md").read_text()


def table_cells(text):
    """Every cell of every markdown table row (header and separator rows excluded)."""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("|") and not re.fullmatch(r"\|(?:-+\|)+", line) \
                and not (i + 1 < len(lines) and re.fullmatch(r"\|(?:-+\|)+", lines[i + 1])):
            yield from (c.strip() for c in line.strip("|").split("|"))


def test_every_section_is_present(report):
    _, text = report
    headings = {ln.lstrip("#").strip() for ln in text.splitlines() if ln.startswith("#")}
    assert set(reproduce.SECTIONS) <= headings


def test_every_number_is_finite(report):
    _, text = report
    cells = list(table_cells(text))
    assert not [c for c in cells if NONFINITE.search(c)]
    numbers = [float(n.replace(",", "")) for c in cells for n in NUMBER.findall(re.sub(r"\(.*?\)", "", c))]
    assert len(numbers) > 100 and all(math.isfinite(x) for x in numbers)
    assert not NONFINITE.search(re.sub(r"\(.*?\)", "", text))  # prose too (links removed)


def test_linked_images_exist(report):
    out, text = report
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(links) >= 20
    for link in links:
        assert os.path.getsize(out / link) > 0, link
    assert (out / "results.json").is_file()


def test_path_tracing_reference_halves_come_from_two_samplers(report):
    """A reference rendered only by a sampler under comparison would share (and hide) its bias."""
    import json
    out, text = report
    pt = json.loads((out / "results.json").read_text())["pt"]
    assert all(len(set(p["reference_samplers"])) == 2 for p in pt)
    assert "`bvh` and `slc`" in text
