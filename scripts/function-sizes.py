#!/usr/bin/env python3
"""Lists the longest function bodies in C++ sources (issue 16: none in lib/ or apps/ over 150 lines).

  scripts/function-sizes.py [--max N] [--top K] [DIR ...]   (default: lib apps tools)

A function is a brace block that opens after a ')' (optionally followed by const, noexcept,
override, an initializer list or a trailing return type) at namespace or class level; lambdas
inside a function count towards it. Comments and string literals are skipped. Lines are counted
from the signature's first line to the closing brace. Exit status 1 when one is longer than --max.
"""
import argparse
import os
import re
import sys


def strip(text):
    # Blank out comments and string/char literals, keeping newlines (so line numbers hold).
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith('//', i):
            j = text.find('\n', i)
            j = n if j < 0 else j
            out.append(' ' * (j - i)); i = j
        elif text.startswith('/*', i):
            j = text.find('*/', i + 2)
            j = n if j < 0 else j + 2
            out.append(re.sub(r'[^\n]', ' ', text[i:j])); i = j
        elif text.startswith('R"', i):
            m = re.match(r'R"([^(]*)\(', text[i:])
            end = ')' + (m.group(1) if m else '') + '"'
            j = text.find(end, i)
            j = n if j < 0 else j + len(end)
            out.append(re.sub(r'[^\n]', ' ', text[i:j])); i = j
        elif c in '"\'':
            j = i + 1
            while j < n and text[j] != c:
                j += 2 if text[j] == '\\' else 1
            out.append(' ' * (j + 1 - i)); i = j + 1
        else:
            out.append(c); i += 1
    return ''.join(out)


def functions(path):
    text = strip(open(path, encoding='utf-8', errors='replace').read())
    results, depth_kinds, i = [], [], 0
    # depth_kinds: a stack of 'scope' (namespace/class/struct/enum/extern) or 'func' or 'other'
    while i < len(text):
        c = text[i]
        if c == '{':
            in_func = 'func' in depth_kinds
            head = text[max(0, i - 400):i]
            kind = 'other'
            if not in_func:
                if re.search(r'\)\s*(const|noexcept|override|final|mutable|->\s*[\w:<>,\s*&]+|\s)*$', head) or \
                   re.search(r'\)\s*:\s*[\w:]+\s*[({][^;{}]*$', head):
                    kind = 'func'
                elif re.search(r'\b(namespace|class|struct|union|enum)\b[^;{}()]*$', head) or \
                        re.search(r'extern\s*$', head):
                    kind = 'scope'
            if kind == 'func':
                # The signature starts after the previous ; { } at this level.
                start = max(head.rfind(';'), head.rfind('}'), head.rfind('{'))
                sig_start = i - len(head) + start + 1
                while sig_start < i and text[sig_start] in ' \n\t':
                    sig_start += 1
                # skip a template<...> line? keep: it is part of the function
                depth_kinds.append(('func', text.count('\n', 0, sig_start) + 1,
                                    text[sig_start:i].strip().split('(')[0].split()[-1:]))
            else:
                depth_kinds.append((kind, 0, None))
        elif c == '}':
            if depth_kinds:
                kind, line0, name = depth_kinds.pop()
                if kind == 'func' and not any(k[0] == 'func' for k in depth_kinds):
                    line1 = text.count('\n', 0, i) + 1
                    results.append((line1 - line0 + 1, path, line0, (name or ['?'])[0]))
        i += 1
    return results


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('dirs', nargs='*', default=['lib', 'apps', 'tools'])
    ap.add_argument('--max', type=int, default=150)
    ap.add_argument('--top', type=int, default=15)
    a = ap.parse_args()
    found = []
    for d in a.dirs:
        for root, _, files in os.walk(d):
            for f in files:
                if f.endswith(('.cc', '.cpp', '.h', '.hpp')):
                    found += functions(os.path.join(root, f))
    found.sort(reverse=True)
    for lines, path, line0, name in found[:a.top]:
        print(f'{lines:5d}  {path}:{line0}  {name}')
    over = [f for f in found if f[0] > a.max]
    print(f'{len(found)} functions; {len(over)} longer than {a.max} lines')
    return 1 if over else 0


if __name__ == '__main__':
    sys.exit(main())
