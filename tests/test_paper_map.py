"""docs/paper-map.md names code as `path.py:name`; every such name must exist."""
import importlib
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parent.parent
MAP = ROOT / "docs" / "paper-map.md"
REF = re.compile(r"`((?:core|app)/[\w/]+\.py):([\w.]+)`")


def refs():
    return REF.findall(MAP.read_text())


def resolve(path: str, name: str):
    module = importlib.import_module(path[:-3].replace("/", "."))
    obj = module
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj


def test_every_reference_in_the_paper_map_exists():
    found = refs()
    assert len(found) > 30
    missing = []
    for path, name in found:
        try:
            resolve(path, name)
        except (ImportError, AttributeError) as exc:
            missing.append(f"{path}:{name} ({exc})")
    assert not missing, missing


def test_the_map_covers_every_equation_and_table():
    text = MAP.read_text()
    for item in [f"Eqn {k}" for k in (3, 4, 5, 8, 9)] + ["Table 1", "Table 2", "Fig 6", "Fig 8", "Fig 9", "4.2"]:
        assert item in text, item


def test_a_wrong_name_is_caught():
    try:
        resolve("core/learning/lem.py", "no_such_rule")
    except AttributeError:
        return
    raise AssertionError("a missing name resolved")
