"""One result file per claim: every file in benchmarks/results is cited by the README, the docs or
the benchmarks' index, and every results file they cite exists."""
import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "benchmarks", "results")
#: Reference images the benchmarks cache there (git-ignored, not claims).
CACHE = {"refs"}


def documents():
    paths = [os.path.join(ROOT, "README.md"), os.path.join(ROOT, "benchmarks", "README.md")]
    for d, _, files in os.walk(os.path.join(ROOT, "docs")):
        paths += [os.path.join(d, f) for f in files if f.endswith(".md")]
    return {p: open(p, encoding="utf-8").read() for p in paths if os.path.exists(p)}


def test_every_result_file_is_cited():
    text = "\n".join(documents().values())
    uncited = [f for f in sorted(os.listdir(RESULTS)) if f not in CACHE and f not in text]
    assert not uncited, f"results nobody cites (delete them, git keeps them, or cite them): {uncited}"


def test_every_cited_result_file_exists():
    missing = []
    for path, text in documents().items():
        for name in re.findall(r"benchmarks/results/([\w.\-]+\.(?:json|md))", text):
            if not os.path.exists(os.path.join(RESULTS, name)):
                missing.append(f"{os.path.relpath(path, ROOT)}: {name}")
    assert not missing, f"cited results that do not exist: {missing}"


def test_no_document_repeats_a_section():
    """A heading appears once per document: an edit that pasted a document into itself (two Install
    sections, two results tables with different figures) reads as a contradiction."""
    repeated = []
    for path, text in documents().items():
        heads = [line for line in text.splitlines() if re.match(r"#{1,6} ", line)]
        repeated += [f"{os.path.relpath(path, ROOT)}: {h}" for h in sorted(set(heads)) if heads.count(h) > 1]
    assert not repeated, f"headings that appear twice: {repeated}"
