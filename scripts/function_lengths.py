#!/usr/bin/env python3
"""The longest functions of C++ files: length in lines, name, file:line.

A function's length counts the lines from the one with its opening brace to the one with the matching
closing brace. Braces in comments, string literals (raw strings included), character literals and
preprocessor lines are ignored. Namespace and class bodies are not functions (the member functions in a
class are); a brace initializer at namespace or class scope is not one either (a lambda in it is). A lambda,
struct or block inside a function counts toward that function; a lambda given as an argument at namespace
scope (DPOD_COMMAND("eval", ..., [](const cli::Args& a) { ... })) is a function of its own.

Usage: function_lengths.py [--top N] [--max LINES] FILE...
  --top N      print the N longest functions (default 15; 0: all)
  --max LINES  print every function longer than LINES instead and exit 1 if there is one
"""
import argparse
import re
import sys
from dataclasses import dataclass

def raw_string_prefix(text, i):
    """Whether the '"' at text[i] follows a raw string's prefix (R, u8R, uR, UR, LR)."""
    j = i
    while j > 0 and (text[j - 1].isalnum() or text[j - 1] == "_"):
        j -= 1
    return text[j:i] in ("R", "u8R", "uR", "UR", "LR")


def blank(text, start, end):
    """text[start:end] with every character but newlines replaced by a space (keeps offsets and lines)."""
    return "".join(c if c == "\n" else " " for c in text[start:end])


def strip_code(text):
    """The text with comments, literal contents and preprocessor lines blanked; offsets and lines kept.

    A string or character literal keeps its quotes (so `extern "C"` still reads as a literal)."""
    out = []
    i, n = 0, len(text)
    line_start = True  # only whitespace since the last newline: a '#' starts a directive
    while i < n:
        c = text[i]
        if c == "\n":
            out.append(c)
            i += 1
            line_start = True
            continue
        if line_start and c == "#":
            j = i
            while j < n and text[j] != "\n":  # the directive, continuation lines included
                if text[j] == "\\" and j + 1 < n and text[j + 1] == "\n":
                    j += 2
                elif text[j : j + 2] == "/*":  # a comment in a directive may span lines
                    k = text.find("*/", j + 2)
                    j = n if k < 0 else k + 2
                else:
                    j += 1
            out.append(blank(text, i, j))
            i = j
            continue
        if not c.isspace():
            line_start = False
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            out.append(blank(text, i, j))
            i = j
        elif text.startswith("/*", i):
            j = text.find("*/", i + 2)
            j = n if j < 0 else j + 2
            out.append(blank(text, i, j))
            i = j
        elif c == '"' and raw_string_prefix(text, i):
            m = re.compile(r'"([^()\\\s]{0,16})\(').match(text, i)
            if not m:  # not a raw string after all
                out.append(c)
                i += 1
                continue
            close = ")" + m.group(1) + '"'
            j = text.find(close, m.end())
            j = n if j < 0 else j + len(close)
            out.append('"' + blank(text, i + 1, j - 1) + '"')
            i = j
        elif c == '"' or (c == "'" and not digit_separator(text, i)):
            j = i + 1
            while j < n and text[j] != c and text[j] != "\n":
                j += 2 if text[j] == "\\" else 1
            j = min(j + 1, n)
            out.append(c + blank(text, i + 1, j - 1) + (text[j - 1] if j - 1 > i else ""))
            i = j
        else:
            out.append(c)
            i += 1
    return "".join(out)


def digit_separator(text, i):
    """Whether the ' at text[i] separates digits (1'000'000) rather than opening a character literal."""
    j = i
    while j > 0 and (text[j - 1].isalnum() or text[j - 1] in "_.'"):
        j -= 1
    return j < i and text[j].isdigit()


@dataclass
class Function:
    name: str
    path: str
    line: int
    length: int


TRAILING = re.compile(
    r"(?:\s+|\bconst|\bvolatile|\bnoexcept|\boverride|\bfinal|\bmutable|\bconstexpr|&&|&"
    r"|->\s*[\w:<>,\s*&]+)$"
)
CTOR_INIT = re.compile(r"\)\s*(?:noexcept\s*)?:(?!:)")


def ends_like_function(head):
    """Whether a '{' after `head` opens a function or lambda body: the head ends with a parameter list,
    after qualifiers and a trailing return type, or with a lambda's capture list."""
    h = head.rstrip()
    while True:
        m = TRAILING.search(h)
        if not m or m.start() == len(h):
            break
        h = h[: m.start()]
    return h.endswith(")") or h.endswith("]")


def matching_open(s, close):
    """The index of the '(' that the ')' at s[close] closes, or -1."""
    depth = 0
    for k in range(close, -1, -1):
        if s[k] == ")":
            depth += 1
        elif s[k] == "(":
            depth -= 1
            if depth == 0:
                return k
    return -1


def function_name(code, original, head_start, brace):
    """A readable name for the function whose body opens at `brace`; the head starts at head_start."""
    head = code[head_start:brace]
    m = re.search(r"\b([A-Z][A-Z0-9_]*)\s*\(", head)  # a macro call at scope: DPOD_COMMAND("eval", ...)
    if m and "[" in head[m.end() :]:
        literal = re.match(r'\s*"([^"]*)"', original[head_start + m.end() : brace])
        return f'{m.group(1)}("{literal.group(1)}") lambda' if literal else f"{m.group(1)} lambda"
    h = head.rstrip()
    while True:
        t = TRAILING.search(h)
        if not t or t.start() == len(h):
            break
        h = h[: t.start()]
    ctor = CTOR_INIT.search(h)
    if ctor:  # Foo::Foo(int a) : a_(a), b_{a}: the name is before the parameter list
        h = h[: ctor.start() + 1]
    if h.endswith(")"):
        open_paren = matching_open(h, len(h) - 1)
        before = h[:open_paren].rstrip() if open_paren >= 0 else h
        if before.endswith("]"):  # a lambda: name it after the variable it initialises, if any
            var = re.search(r"([A-Za-z_]\w*)\s*=\s*\[[^\]]*\]$", before)
            return f"{var.group(1)} (lambda)" if var else "lambda"
        op = re.search(r"((?:[A-Za-z_]\w*::)*operator\s*(?:\(\)|[^\s(]+))$", before)
        if op:
            return re.sub(r"\s+", "", op.group(1))
        name = re.search(r"(~?[A-Za-z_][\w:~<>]*)$", before)
        if name:
            if re.fullmatch(r"[A-Z][A-Z0-9_]*", name.group(1)):  # a macro: TEST(Suite, Name)
                return re.sub(r"\s+", " ", original[head_start + len(before) - len(name.group(1)) : head_start + len(h)].strip())
            return name.group(1)
    return "lambda"


def scan(path):
    """The functions of one file."""
    with open(path, encoding="utf-8", errors="replace") as f:
        original = f.read()
    code = strip_code(original)
    line_of = []
    line = 1
    for c in code:
        line_of.append(line)
        if c == "\n":
            line += 1
    functions = []
    # Contexts: "scope" (file, namespace, class: functions are defined here) and "data" (a brace initializer
    # at scope: a lambda in it is a function). A function body is skipped whole, by brace matching.
    stack = ["scope"]
    head_start = 0  # where the declaration in progress began (after the last ';', '{' or '}' at scope)
    parens = 0  # open '(' in the declaration in progress
    i, n = 0, len(code)
    while i < n:
        c = code[i]
        if c == "(":
            parens += 1
        elif c == ")":
            parens = max(parens - 1, 0)
        elif c == ";" and stack[-1] == "scope" and parens == 0:
            head_start = i + 1
        elif c == "}":
            if len(stack) > 1:
                stack.pop()
            if stack[-1] == "scope":
                head_start, parens = i + 1, 0
        elif c == "{":
            head = code[head_start:i]
            kind = classify(head, stack[-1], parens)
            if kind == "function":
                end = skip_braces(code, i)
                name = function_name(code, original, head_start, i)
                functions.append(Function(name, path, line_of[i], line_of[min(end, n - 1)] - line_of[i] + 1))
                i = end + 1
                if stack[-1] == "scope" and parens == 0:
                    head_start = i
                continue
            if kind == "member-init":  # Foo() : a_{1} {...}: part of the declaration in progress
                i = skip_braces(code, i) + 1
                continue
            stack.append(kind)
            if kind == "scope":
                head_start, parens = i + 1, 0
        i += 1
    return functions


def classify(head, context, parens):
    """What a '{' after `head` opens: "function", "scope", "data" or "member-init"."""
    if context == "scope" and parens == 0:
        if re.search(r"\bnamespace\b", head) or re.search(r'\bextern\s*"[^"]*"\s*$', head):
            return "scope"
        if CTOR_INIT.search(head) and not ends_like_function(head):
            return "member-init"
        if ends_like_function(head):
            return "function"
        if re.search(r"\benum\b", head) or "=" in head:
            return "data"
        if re.search(r"\b(?:class|struct|union)\b", head):
            return "scope"
        return "data"
    # Inside parentheses at scope, or in an initializer: only a lambda's body is a function.
    tail = re.sub(r"\s+", " ", head[-200:]).rstrip()
    if re.search(r"(?:\]|\)|\bmutable|\bnoexcept|->\s*[\w:<>,\s*&]+)$", tail) and re.search(r"\]", tail):
        return "function"
    return "data"


def skip_braces(code, i):
    """The index of the '}' matching the '{' at code[i] (the last index if unmatched)."""
    depth = 0
    for k in range(i, len(code)):
        if code[k] == "{":
            depth += 1
        elif code[k] == "}":
            depth -= 1
            if depth == 0:
                return k
    return len(code) - 1


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--top", type=int, default=15)
    p.add_argument("--max", type=int)
    p.add_argument("files", nargs="+")
    args = p.parse_args()
    functions = []
    for path in args.files:
        functions += scan(path)
    functions.sort(key=lambda f: (-f.length, f.path, f.line))
    if args.max is not None:
        long = [f for f in functions if f.length > args.max]
        for f in long:
            print(f"{f.length:5d}  {f.name}  {f.path}:{f.line}")
        if long:
            print(f"FAIL: {len(long)} function(s) longer than {args.max} lines in {len(args.files)} file(s)")
            return 1
        print(f"ok: {len(functions)} functions in {len(args.files)} file(s), none longer than {args.max} lines"
              + (f" (longest {functions[0].length}: {functions[0].name}, {functions[0].path}:{functions[0].line})"
                 if functions else ""))
        return 0
    for f in functions[: args.top or None]:
        print(f"{f.length:5d}  {f.name}  {f.path}:{f.line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
