"""`lemsoccer lessons`: the lessons the dashboard offers, and a check of lesson files.

``lemsoccer lessons`` lists them (id, section, title); ``--dir DIR`` reads another folder
(as ``serve --lessons DIR`` would offer it); ``--check FILE ...`` validates lesson files
against the schema (app/lessons.py, docs/lessons.md), one line a file, exit 2 if any fails.
"""
from __future__ import annotations

import sys
from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("lessons", help="list the dashboard's lessons, or check lesson files")
    p.add_argument("--dir", default=None, help="a folder of lesson files (default: the built-in lessons)")
    p.add_argument("--check", nargs="+", default=None, metavar="FILE",
                   help="check these lesson files (schema, settings, comparisons, evaluations)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..lessons import load_lessons, read_lesson

    if args.check:
        bad = 0
        seen: dict[str, str] = {}
        for name in args.check:
            path = Path(name)
            if not path.is_file():
                print(f"{name}: error: no such file", file=sys.stderr)
                bad += 1
                continue
            try:
                lesson = read_lesson(path)
            except ValueError as exc:
                print(f"error: {exc}", file=sys.stderr)
                bad += 1
                continue
            if lesson.id in seen:
                print(f"{name}: error: lesson id {lesson.id!r} is used by {seen[lesson.id]} too", file=sys.stderr)
                bad += 1
                continue
            seen[lesson.id] = name
            print(f"{name}: ok: lesson {lesson.id}, {lesson.title} ({lesson.section}), "
                  f"{len(lesson.steps)} steps, {len(lesson.comparisons)} comparison runs, "
                  f"{len(lesson.evaluations)} evaluations")
        return 2 if bad else 0
    for lesson in load_lessons(args.dir).values():
        print(f"{lesson.id:>3}  {lesson.section:<24} {lesson.title}")
    return 0
