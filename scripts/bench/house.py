#!/usr/bin/env python3
"""
The size of the house: modules, lines, and the longest functions of a source tree.

    python3 scripts/bench/house.py [ROOT] [--top 5] [--over 100]

A function's code lines are its lines that are neither blank, nor comments, nor its
docstring (nested functions are counted in the function that holds them and on their own).
With ``--over N`` it lists every function of more than ``N`` code lines and exits 1 if
there is one.
"""

from __future__ import annotations

import argparse
import ast
import io
from pathlib import Path
import sys
import tokenize
from typing import List, Set, Tuple

#: Default number of longest functions listed.
DEFAULT_TOP = 5


def code_lines(source: str) -> Set[int]:
    """Return the numbers of the lines that hold code (not blank, not only a comment)."""
    lines: Set[int] = set()
    skip = (tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT,
            tokenize.DEDENT, tokenize.ENCODING, tokenize.ENDMARKER)
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type not in skip:
            lines.update(range(tok.start[0], tok.end[0] + 1))
    return lines


def functions(path: Path) -> List[Tuple[int, str]]:
    """Return ``(code lines, 'path:line name')`` for every function defined in ``path``."""
    source = path.read_text(encoding='utf-8')
    code = code_lines(source)
    found = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        span = set(range(node.lineno, node.end_lineno + 1)) & code
        doc = node.body[0] if node.body else None
        if isinstance(doc, ast.Expr) and isinstance(getattr(doc, 'value', None),
                                                    ast.Constant) \
                and isinstance(doc.value.value, str):
            span -= set(range(doc.lineno, doc.end_lineno + 1))
        found.append((len(span), f'{path}:{node.lineno} {node.name}'))
    return found


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('root', nargs='?', default='mas_sync_ros')
    parser.add_argument('--top', type=int, default=DEFAULT_TOP)
    parser.add_argument('--over', type=int, default=None)
    args = parser.parse_args(argv)
    files = sorted(Path(args.root).rglob('*.py'))
    lines = sum(len(f.read_text(encoding='utf-8').splitlines()) for f in files)
    funcs = sorted((f for p in files for f in functions(p)), reverse=True)
    print(f'{args.root}: {len(files)} modules, {lines} lines')
    for n, where in funcs[:args.top]:
        print(f'  {n:4d} code lines  {where}')
    if args.over is None:
        return 0
    long = [(n, where) for n, where in funcs if n > args.over]
    for n, where in long:
        print(f'over {args.over}: {n} {where}')
    return 1 if long else 0


if __name__ == '__main__':
    sys.exit(main())
