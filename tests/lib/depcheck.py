"""depcheck.py - every program, absolute path and Python module that the
tests and scripts use comes from a Debian package the Makefile installs, or
from one that every Debian system has.

Run by tests/deps.sh (under /usr/bin/python3, standard library only):

    /usr/bin/python3 tests/lib/depcheck.py [--root DIR] [--path P] [-v]

What is read (relative to --root, the repository by default): tests/*.sh,
tests/lib/*.sh, tests/lib/*.py, tests/*.c, perf/*.sh, perf/*.py, tools/*.sh, .ci/run and the
Makefile (its recipe lines and its $(shell ...) calls).

What counts as allowed: the packages of the Makefile's lists (PACKAGES,
TEST_PACKAGES and any other NAME_PACKAGES; PERF_PACKAGES only for perf/
files), the packages that are Essential: yes or Priority: required, and
everything those depend on (Depends and Pre-Depends, as apt-get
--no-install-recommends installs them), read from dpkg's status with one
dpkg-query call.  A file's owners come from one batched dpkg -S call over
the file, its /usr-merged alias (/bin/x and /usr/bin/x) and the links it
goes through (/usr/bin/awk -> /etc/alternatives/awk -> /usr/bin/mawk).

What is checked:
  programs  command words of the shell code (after | ; & && || ( $( ` and
            then do else elif if while until !, past VAR=value assignments
            and the prefixes time timeout env exec nohup nice xargs stdbuf
            xvfb-run command; `command -v NAME` probes NAME), resolved on
            Debian's PATH only (never the caller's PATH: a pyenv shim is not
            a fresh machine's python3), and the #! interpreter.  Not checked:
            shell builtins and keywords, functions the file defines,
            commands that are expansions ("$BUILD/x", $cmd) and relative
            paths (the project's own programs).  Single-quoted strings (awk
            and sed programs) and heredoc bodies are not shell code; an
            unquoted heredoc's $(...) is.  In the Makefile, $(NAME) is
            expanded by make itself (so $(CC) is cc); in C files, the
            string handed to system() or popen() (or the snprintf format
            that built it) is shell code.
  paths     absolute paths under /usr /bin /sbin /lib /lib64 /etc /opt
            /root /home /srv in code (not comments): must exist and belong
            to an allowed package.
  modules   imports of tests/lib/*.py, perf/*.py and of Python heredocs
            (a heredoc fed to a python command or written to a *.py file):
            resolved by /usr/bin/python3 -I; the module's file must belong
            to an allowed package (the standard library is libpython3.X-
            stdlib, which python3 depends on).  Sibling modules of a file
            are the project's own.

A file may declare names it only probes for, or that run elsewhere (under
pvbatch, under Slurm):  "# deps: optional NAME... [-- why]".  Such a name is
not required to exist or be listed; a declared name the file never uses is a
problem (the declaration went stale).

Prints one line per problem, "FILE:LINE: KIND NAME: why" (a problem seen
on several lines of a file is printed once with the count of the others),
then "deps: N programs, M paths, K modules checked, E problems".  Exits 1 on
any problem, 2 on a usage error.  -v also prints every name checked and the
package it comes from.
"""
import argparse
import ast
import glob
import json
import os
import re
import subprocess
import sys

# deps: optional /usr/local/sbin /usr/local/bin -- PATH entries, not files
DEBIAN_PATH = "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"
PYTHON = "/usr/bin/python3"

BUILTINS = set(
    ". : [ alias bg break cd chdir command continue echo eval exec exit "
    "export false fc fg getopts hash jobs kill local printf pwd read "
    "readonly return set shift test times trap true type ulimit umask "
    "unalias unset wait".split())
KEYWORDS_OPEN = {"if", "then", "else", "elif", "do", "while", "until", "!",
                 "{"}
KEYWORDS_CLOSE = {"fi", "done", "esac", "}"}
# Prefixes that run the command after them, and their options that take an
# argument (their other options are flags); timeout's duration and
# taskset's mask are one positional argument before the command.
PREFIXES = {
    "time": {"-f", "-o", "--format", "--output"},
    "timeout": {"-s", "-k", "--signal", "--kill-after"},
    "env": {"-u", "-C", "-S", "--unset", "--chdir", "--split-string"},
    "exec": set(),
    "nohup": set(),
    "nice": {"-n", "--adjustment"},
    "xargs": {"-n", "-L", "-P", "-s", "-I", "-d", "-a", "-E",
              "--max-args", "--max-lines", "--max-procs", "--delimiter",
              "--arg-file"},
    "stdbuf": {"-i", "-o", "-e"},
    "xvfb-run": {"-n", "-s", "-f", "-e", "-p", "-w", "--server-num",
                 "--server-args", "--auth-file", "--error-file",
                 "--xauth-protocol", "--wait"},
    "command": set(),
}
POSITIONAL = {"timeout": 1}
# `time` is a keyword of bash, but dash (/bin/sh) runs /usr/bin/time.
EXTERNAL_PREFIXES = {"time", "timeout", "env", "nohup", "nice", "xargs",
                     "stdbuf", "xvfb-run"}

PATH_RE = re.compile(
    r"(?:(?<=-I)|(?<=-L)|(?<![\w.$}~/@%+-]))"
    r"(/(?:usr|bin|sbin|lib|lib64|etc|opt|root|home|srv)(?![\w.+@%=-])"
    r"(?:/[\w.+@%=-]*)*)")
OPTIONAL_RE = re.compile(r"^\s*(?:#|//|/\*|\*)\s*deps:\s*optional\s+(.*)")
ASSIGN_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*=")
NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class Problems:
    """Problems keyed by (file, kind, name, why); first line and count."""

    def __init__(self):
        self.seen = {}

    def add(self, file, line, kind, name, why):
        key = (file, kind, name, why)
        if key in self.seen:
            self.seen[key][1] += 1
        else:
            self.seen[key] = [line, 0]

    def lines(self):
        out = []
        for (file, kind, name, why), (line, more) in sorted(
                self.seen.items(), key=lambda kv: (kv[0][0], kv[1][0])):
            extra = " (and %d more line%s)" % (more, "s" * (more > 1)) \
                if more else ""
            out.append("%s:%d: %s %s: %s%s" % (file, line, kind, name, why,
                                                extra))
        return out


# ---------------------------------------------------------------------------
# Shell: a lexer that knows quoting, substitutions and heredocs, and an
# analyser that finds the command words.

class Word:
    __slots__ = ("lit", "line", "dyn", "assign", "quoted")

    def __init__(self, line):
        self.lit, self.line, self.dyn = "", line, False
        self.assign, self.quoted = False, False


class Heredoc:
    __slots__ = ("line", "body", "quoted", "cmd")

    def __init__(self, line, body, quoted, cmd):
        self.line, self.body, self.quoted, self.cmd = line, body, quoted, cmd


class Lexer:
    """Splits shell code into words and operators.  Command substitutions
    become separate token lists in .subs (each one starts a command list);
    comments and heredoc bodies are recorded as spans of the text, so the
    path scan can leave them out."""

    def __init__(self, s, line=1):
        self.s, self.i, self.line = s, 0, line
        self.subs, self.heredocs, self.blank = [], [], []
        self.pending = []

    # -- helpers -----------------------------------------------------------
    def _count(self, a, b):
        self.line += self.s.count("\n", a, b)

    def _skip_quote(self, w):
        """At a single quote: appends the literal text to w."""
        j = self.s.find("'", self.i + 1)
        j = len(self.s) if j < 0 else j
        w.lit += self.s[self.i + 1:j]
        self._count(self.i, j)
        self.i = j + 1
        w.quoted = True

    def _sub(self, start, end, line):
        """Lexes s[start:end] as its own command list."""
        inner = Lexer(self.s[start:end], line)
        toks = inner.run()
        self.subs.append(toks)
        self.subs.extend(inner.subs)
        self.heredocs.extend(inner.heredocs)
        self.blank.extend((a + start, b + start) for a, b in inner.blank)

    def _match_paren(self, j):
        """Index of the ')' closing a '(' just before j, quotes respected."""
        s, depth = self.s, 1
        while j < len(s):
            c = s[j]
            if c == "\\":
                j += 2
                continue
            if c == "'":
                k = s.find("'", j + 1)
                j = len(s) if k < 0 else k + 1
                continue
            if c == '"':
                j = self._match_dq(j + 1) + 1
                continue
            if c == "#" and (j == 0 or s[j - 1] in " \t\n;(|&"):
                k = s.find("\n", j)
                j = len(s) if k < 0 else k
                continue
            if c == "(":
                depth += 1
            elif c == ")":
                depth -= 1
                if depth == 0:
                    return j
            j += 1
        return len(s)

    def _match_dq(self, j):
        """Index of the '"' closing a double-quoted string starting at j."""
        s = self.s
        while j < len(s):
            c = s[j]
            if c == "\\":
                j += 2
                continue
            if c == '"':
                return j
            if c == "$" and s.startswith("$(", j):
                j = self._match_paren(j + 2) + 1
                continue
            if c == "`":
                k = self._match_backtick(j + 1)
                j = k + 1
                continue
            j += 1
        return len(s)

    def _match_backtick(self, j):
        s = self.s
        while j < len(s):
            if s[j] == "\\":
                j += 2
                continue
            if s[j] == "`":
                return j
            j += 1
        return len(s)

    def _match_brace(self, j):
        """Index of the '}' closing '${' before j."""
        s, depth = self.s, 1
        while j < len(s):
            c = s[j]
            if c == "\\":
                j += 2
                continue
            if c == "'":
                k = s.find("'", j + 1)
                j = len(s) if k < 0 else k + 1
                continue
            if c == '"':
                j = self._match_dq(j + 1) + 1
                continue
            if c == "{":
                depth += 1
            elif c == "}":
                depth -= 1
                if depth == 0:
                    return j
            j += 1
        return len(s)

    def _dollar(self, w):
        """At '$': consumes one expansion; marks w dynamic."""
        s, i = self.s, self.i
        w.dyn = True
        if s.startswith("$((", i):
            j = i + 3
            depth = 2
            while j < len(s) and depth:
                depth += {"(": 1, ")": -1}.get(s[j], 0)
                j += 1
            self._count(i, j)
            self.i = j
        elif s.startswith("$(", i):
            end = self._match_paren(i + 2)
            self._sub(i + 2, end, self.line)
            self._count(i, end)
            self.i = end + 1
        elif s.startswith("${", i):
            end = self._match_brace(i + 2)
            k = s.find("$(", i + 2, end)
            while k >= 0:   # ${x:-$(cmd)}; ${x:-$((n - 1))} is arithmetic
                e = self._match_paren(k + 2)
                if not s.startswith("$((", k):
                    self._sub(k + 2, e, self.line + s.count("\n", i, k))
                k = s.find("$(", e, end)
            self._count(i, end)
            self.i = end + 1
        else:
            m = NAME_RE.match(s, i + 1)
            if m:
                self.i = m.end()
            elif i + 1 < len(s) and (s[i + 1].isdigit() or
                                     s[i + 1] in "@*#?$!-"):
                self.i = i + 2
            else:
                w.dyn = False
                w.lit += "$"
                self.i = i + 1

    def _backtick(self, w):
        j = self._match_backtick(self.i + 1)
        inner = re.sub(r"\\([\\`$])", r"\1", self.s[self.i + 1:j])
        lx = Lexer(inner, self.line)
        self.subs.append(lx.run())
        self.subs.extend(lx.subs)
        self._count(self.i, j)
        self.i = j + 1
        w.dyn = True

    def _dq(self, w):
        """At '"': the double-quoted string."""
        s = self.s
        self.i += 1
        w.quoted = True
        while self.i < len(s):
            c = s[self.i]
            if c == '"':
                self.i += 1
                return
            if c == "\\" and self.i + 1 < len(s):
                nxt = s[self.i + 1]
                if nxt == "\n":
                    self.line += 1
                elif nxt in '$`"\\':
                    w.lit += nxt
                else:
                    w.lit += c + nxt
                self.i += 2
            elif c == "$":
                self._dollar(w)
            elif c == "`":
                self._backtick(w)
            else:
                if c == "\n":
                    self.line += 1
                w.lit += c
                self.i += 1

    def _word(self):
        """Reads one word at self.i (not at an operator or blank)."""
        s = self.s
        w = Word(self.line)
        start = self.i
        while self.i < len(s):
            c = s[self.i]
            if c in " \t\n|&;()<>":
                break
            if c == "\\":
                if self.i + 1 < len(s) and s[self.i + 1] == "\n":
                    self.line += 1
                else:
                    w.lit += s[self.i + 1:self.i + 2]
                    w.quoted = True
                self.i += 2
            elif c == "'":
                self._skip_quote(w)
            elif c == '"':
                self._dq(w)
            elif c == "$":
                self._dollar(w)
            elif c == "`":
                self._backtick(w)
            else:
                w.lit += c
                self.i += 1
        w.assign = bool(ASSIGN_RE.match(s, start))
        return w

    def _heredoc_bodies(self, cmd):
        """After a newline: reads the bodies of the pending heredocs."""
        s = self.s
        for delim, strip, quoted in self.pending:
            start, line0 = self.i, self.line
            body = []
            while self.i < len(s):
                j = s.find("\n", self.i)
                j = len(s) if j < 0 else j
                text = s[self.i:j]
                self.i = min(j + 1, len(s))
                self.line += 1
                if (text.lstrip("\t") if strip else text) == delim:
                    break
                body.append(text)
            body_text = "\n".join(body)
            self.blank.append((start, self.i))
            self.heredocs.append(Heredoc(line0, body_text, quoted, cmd))
            if not quoted:   # $(...) in an unquoted body runs
                lx = Lexer(body_text.replace('"', " "), line0)
                lx.i = 0
                dummy = Word(line0)
                while lx.i < len(lx.s):
                    c = lx.s[lx.i]
                    if c == "\\":
                        lx.i += 2
                    elif c == "$":
                        lx._dollar(dummy)
                    elif c == "`":
                        lx._backtick(dummy)
                    else:
                        lx.line += c == "\n"
                        lx.i += 1
                self.subs.extend(lx.subs)
        self.pending = []

    def run(self):
        """The tokens: Word objects and (op, line) tuples."""
        s, toks = self.s, []
        line_start = 0
        while self.i < len(s):
            c = s[self.i]
            if c in " \t":
                self.i += 1
            elif c == "\\" and s.startswith("\\\n", self.i):
                self.i += 2
                self.line += 1
            elif c == "\n":
                toks.append(("nl", self.line))
                self.i += 1
                self.line += 1
                if self.pending:
                    self._heredoc_bodies(toks[line_start:])
                line_start = len(toks)
            elif c == "#":
                j = s.find("\n", self.i)
                j = len(s) if j < 0 else j
                self.blank.append((self.i, j))
                self.i = j
            elif c in "|&;()<>":
                for op in ("&&", "||", ";;", "<<-", "<<", ">>", ">&", "<&",
                           ">|", "<>", "|", "&", ";", "(", ")", "<", ">"):
                    if s.startswith(op, self.i):
                        break
                self.i += len(op)
                if op in ("<<", "<<-"):
                    while self.i < len(s) and s[self.i] in " \t":
                        self.i += 1
                    d = self._word()
                    self.pending.append((d.lit, op == "<<-", d.quoted))
                    toks.append(("heredoc", self.line))
                elif op in ("<", ">", ">>", ">&", "<&", ">|", "<>"):
                    toks.append(("redir", self.line))
                else:
                    toks.append((op, self.line))
            else:
                w = self._word()
                if (self.i < len(s) and s[self.i] in "<>" and w.lit.isdigit()
                        and not w.quoted and not w.dyn):
                    continue    # 2>&1: the fd of a redirection
                toks.append(w)
        return toks


def shell_functions(token_lists):
    """Names defined as NAME() anywhere in the token lists."""
    names = set()
    for toks in token_lists:
        for k in range(len(toks) - 2):
            a, b, c = toks[k], toks[k + 1], toks[k + 2]
            if (isinstance(a, Word) and not a.dyn and
                    isinstance(b, tuple) and b[0] == "(" and
                    isinstance(c, tuple) and c[0] == ")"):
                names.add(a.lit)
    return names


def command_words(toks, functions):
    """Yields (kind, name, line) for each program the token list runs:
    kind 'run' or 'probe' (command -v NAME)."""
    expect = True
    mode = None          # None, 'for', 'case_word', 'case_in', 'case_pat'
    case_depth = 0
    k, n = 0, len(toks)
    while k < n:
        t = toks[k]
        k += 1
        if isinstance(t, tuple):
            op = t[0]
            if op in ("redir", "heredoc"):
                if op == "redir" and k < n and isinstance(toks[k], Word):
                    k += 1          # the redirection's target
                continue
            if mode == "for":
                continue
            if op == ";;":
                mode = "case_pat" if case_depth else None
                expect = False
            elif op == ")":
                if mode == "case_pat":
                    mode = None
                    expect = True
                else:
                    expect = False
            elif op == "(" and mode == "case_pat":
                pass
            elif op == "nl" and mode in ("case_pat", "case_in", "case_word"):
                pass
            elif mode == "case_pat" and op == "|":
                pass
            else:
                expect = True
            continue
        w = t
        if mode == "case_word":
            mode = "case_in"
            continue
        if mode == "case_in":
            if w.lit == "in" and not w.quoted:
                mode = "case_pat"
            continue
        if mode == "case_pat":
            if w.lit == "esac" and not w.quoted:
                case_depth -= 1
                mode = None
                expect = False
            continue
        if mode == "for":
            if w.lit == "do" and not w.quoted:
                mode = None
                expect = True
            continue
        if not expect:
            continue
        if w.assign:
            continue
        if w.dyn:
            expect = False
            continue
        name = w.lit
        if not w.quoted:
            if name in KEYWORDS_OPEN:
                continue
            if name in KEYWORDS_CLOSE:
                expect = False
                continue
            if name == "for":
                mode = "for"
                continue
            if name == "case":
                mode = "case_word"
                case_depth += 1
                continue
        # NAME() { ...: a function definition
        if (k + 1 < n and isinstance(toks[k], tuple) and toks[k][0] == "("
                and isinstance(toks[k + 1], tuple) and toks[k + 1][0] == ")"):
            k += 2
            expect = True
            continue
        expect = False
        base = name.rsplit("/", 1)[-1]
        if "/" in name:
            if not name.startswith("/"):
                continue        # the project's own program
            yield ("run", name, w.line)
        elif name in functions or name in BUILTINS:
            if name not in ("command", "exec"):
                continue
        elif name:
            yield ("run", name, w.line)
        if base not in PREFIXES:
            continue
        # a prefix: skip its options, then the next word is a command
        if base == "command" and k < n and isinstance(toks[k], Word) \
                and toks[k].lit in ("-v", "-V"):
            k += 1
            while k < n and isinstance(toks[k], Word):
                p = toks[k]
                if not p.dyn and p.lit and not p.lit.startswith("-"):
                    yield ("probe", p.lit, p.line)
                k += 1
            continue
        takes_arg = PREFIXES[base]
        positional = POSITIONAL.get(base, 0)
        while k < n and isinstance(toks[k], Word):
            p = toks[k]
            if p.lit.startswith("-") and not p.dyn:
                k += 1
                if p.lit in takes_arg:
                    k += 1
                continue
            if base == "env" and p.assign:
                k += 1
                continue
            if positional:
                positional -= 1
                k += 1
                continue
            break
        expect = True


# ---------------------------------------------------------------------------
# Collecting what each file uses

class Use:
    __slots__ = ("kind", "name", "file", "line")

    def __init__(self, kind, name, file, line):
        self.kind, self.name, self.file, self.line = kind, name, file, line


class Collector:
    def __init__(self, root):
        self.root = root
        self.programs, self.paths, self.modules = [], [], []
        self.optional = {}      # file -> {name: line}
        self.make_vars = {}

    def rel(self, path):
        return os.path.relpath(path, self.root)

    # -- common ------------------------------------------------------------
    def scan_paths(self, file, text, line0=1):
        for m in PATH_RE.finditer(text):
            p = m.group(1).rstrip(".,:=")
            nxt = text[m.end():m.end() + 1]
            if nxt and nxt in "$*?[{`":
                continue        # built at run time
            line = line0 + text.count("\n", 0, m.start())
            self.paths.append(Use("path", p, file, line))

    def declarations(self, file, text):
        for ln, line in enumerate(text.split("\n"), 1):
            m = OPTIONAL_RE.search(line)
            if not m:
                continue
            rest = re.split(r"\s--(?:\s|$)|\*/|\(", m.group(1))[0]
            for name in rest.split():
                self.optional.setdefault(file, {})[name] = ln

    def shebang(self, file, text):
        if not text.startswith("#!"):
            return
        words = text[2:].split("\n", 1)[0].split()
        if not words:
            return
        self.programs.append(Use("run", words[0], file, 1))
        self.paths.append(Use("path", words[0], file, 1))
        if os.path.basename(words[0]) == "env":
            for w in words[1:]:
                if not w.startswith("-") and "=" not in w:
                    self.programs.append(Use("run", w, file, 1))
                    break

    # -- shell -------------------------------------------------------------
    def shell(self, file, code, line0=1, scan_paths=True):
        lx = Lexer(code, line0)
        toks = lx.run()
        lists = [toks] + lx.subs
        funcs = shell_functions(lists) | self.sourced_functions(lists)
        for tl in lists:
            for kind, name, line in command_words(tl, funcs):
                self.programs.append(Use(kind, name, file, line))
        if scan_paths:
            chars = list(code)
            for a, b in lx.blank:
                for j in range(a, min(b, len(chars))):
                    if chars[j] != "\n":
                        chars[j] = " "
            self.scan_paths(file, "".join(chars), line0)
        for h in lx.heredocs:
            if self.heredoc_is_python(h):
                self.python(file, h.body, h.line + 1, heredoc=True)
            elif scan_paths:
                self.scan_paths(file, h.body, h.line + 1)

    def sourced_functions(self, lists):
        """The functions of the project files sourced with ". FILE"."""
        names = set()
        for toks in lists:
            for k in range(len(toks) - 1):
                a, b = toks[k], toks[k + 1]
                if isinstance(a, Word) and a.lit == "." and not a.quoted and \
                        isinstance(b, Word) and not b.dyn:
                    f = os.path.join(self.root, b.lit)
                    if os.path.isfile(f):
                        lx = Lexer(open(f, encoding="utf-8",
                                        errors="replace").read())
                        names |= shell_functions([lx.run()] + lx.subs)
        return names

    @staticmethod
    def heredoc_is_python(h):
        words = [t for t in h.cmd if isinstance(t, Word)]
        for w in words:
            if "python" in w.lit.rsplit("/", 1)[-1] or w.lit.endswith(".py"):
                return True
        return False

    def shell_file(self, path):
        file = self.rel(path)
        text = open(path, encoding="utf-8", errors="replace").read()
        self.shebang(file, text)
        self.declarations(file, text)
        self.shell(file, text)

    # -- Python ------------------------------------------------------------
    def python(self, file, text, line0=1, heredoc=False, here=None):
        try:
            tree = ast.parse(text)
        except SyntaxError as e:
            self.modules.append(Use("syntax", "%s" % e.msg, file,
                                    line0 + (e.lineno or 1) - 1))
            return
        docs = set()
        for node in ast.walk(tree):
            if isinstance(node, (ast.Module, ast.FunctionDef, ast.ClassDef,
                                 ast.AsyncFunctionDef)) and node.body:
                first = node.body[0]
                if isinstance(first, ast.Expr) and \
                        isinstance(first.value, ast.Constant):
                    docs.add(id(first.value))
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            for nm in names:
                top = nm.split(".")[0]
                if here and (os.path.exists(os.path.join(here, top + ".py"))
                             or os.path.isdir(os.path.join(here, top))):
                    continue        # a sibling: the project's own
                self.modules.append(Use("module", top, file,
                                        line0 + node.lineno - 1))
            if isinstance(node, ast.Constant) and isinstance(node.value, str) \
                    and id(node) not in docs:
                for m in PATH_RE.finditer(node.value):
                    self.paths.append(Use("path", m.group(1).rstrip(".,:="),
                                          file, line0 + node.lineno - 1))

    def python_file(self, path):
        file = self.rel(path)
        text = open(path, encoding="utf-8", errors="replace").read()
        self.shebang(file, text)
        self.declarations(file, text)
        self.python(file, text, here=os.path.dirname(path))

    # -- C -----------------------------------------------------------------
    def c_file(self, path):
        file = self.rel(path)
        text = open(path, encoding="utf-8", errors="replace").read()
        self.declarations(file, text)
        # comments out, newlines kept; string literals found after that
        code = re.sub(r"/\*.*?\*/|//[^\n]*",
                      lambda m: re.sub(r"[^\n]", " ", m.group(0)), text,
                      flags=re.S)
        lit_re = re.compile(r'"((?:[^"\\\n]|\\.)*)"')
        for m in lit_re.finditer(code):
            self.scan_paths(file, m.group(1), code.count("\n", 0, m.start())
                            + 1)
        for m in re.finditer(r"\b(system|popen)\s*\(\s*", code):
            line = code.count("\n", 0, m.start()) + 1
            rest = code[m.end():]
            lit = lit_re.match(rest)
            if lit:
                cmd = lit.group(1)
            else:
                ident = re.match(r"(\w+)", rest)
                if not ident:
                    continue
                # the latest snprintf/sprintf into that buffer before it
                fmts = list(re.finditer(
                    r"\bs?n?printf\s*\(\s*%s\s*,[^\"]*\"((?:[^\"\\\n]|\\.)*)\""
                    % re.escape(ident.group(1)), code[:m.start()]))
                if not fmts:
                    continue
                cmd = fmts[-1].group(1)
                line = code.count("\n", 0, fmts[-1].start()) + 1
            cmd = re.sub(r"%[-+ #0-9.]*[a-z]+", "$X", cmd)
            cmd = cmd.replace('\\"', '"').replace("\\\\", "\\")
            self.shell(file, cmd, line, scan_paths=False)

    # -- Makefile ----------------------------------------------------------
    def makefile(self, path):
        file = self.rel(path)
        text = open(path, encoding="utf-8", errors="replace").read()
        self.declarations(file, text)
        lines = text.split("\n")
        recipes = []            # (line, text) of each recipe line, joined
        other = []              # (line, text) of the rest
        in_rule = False
        k = 0
        while k < len(lines):
            start = k
            logical = lines[k]
            while logical.endswith("\\") and k + 1 < len(lines):
                k += 1
                logical += "\n" + lines[k]
            k += 1
            if logical.startswith("\t") and in_rule:
                recipes.append((start + 1, logical[1:]))
                continue
            stripped = logical.strip()
            if not stripped or stripped.startswith("#"):
                continue
            code = logical.split("#", 1)[0]
            if re.match(r"^[^=#]*[^:=?+!]:(?![=:])", code) and \
                    not re.match(r"^\s*(ifeq|ifneq|ifdef|ifndef|else|endif|"
                                 r"define|endef|export|-?include)\b", code):
                in_rule = True
                target, _, rest = code.partition(":")
                if ";" in rest:
                    recipes.append((start + 1, rest.split(";", 1)[1]))
            else:
                in_rule = False
            other.append((start + 1, code))
        names = set()
        for _, r in recipes:
            names.update(re.findall(r"\$[({]([A-Za-z_][A-Za-z0-9_]*)[)}]", r))
        self.make_vars = self.query_make(path, sorted(names))
        for line, r in recipes:
            r = re.sub(r"^[@+-]+", "", r.lstrip())
            self.shell(file, self.expand_make(r), line)
        for line, code in other:
            for body_start in [m.end() for m in
                               re.finditer(r"\$\(shell\s+", code)]:
                depth, j = 1, body_start
                while j < len(code) and depth:
                    depth += {"(": 1, ")": -1}.get(code[j], 0)
                    j += 1
                body = self.expand_make(code[body_start:j - 1])
                self.shell(file, body, line + code.count("\n", 0,
                                                          body_start))
            chars = re.sub(r"\$\(shell\s+", " ", code)
            self.scan_paths(file, chars, line)

    def query_make(self, path, names):
        """The values make gives the variables NAMES in the Makefile, in
        a clean environment (a fresh machine sets neither CC nor
        MAKEFLAGS)."""
        if not names:
            return {}
        rule = ("_depcheck_vars: ; $(foreach v,$(_DEPCHECK),"
                "$(info _DEPCHECK $(v)=$($(v))))@:")
        env = {"PATH": DEBIAN_PATH, "LC_ALL": "C"}
        try:
            r = subprocess.run(
                ["make", "-s", "--no-print-directory", "-f",
                 os.path.basename(path), "--eval", rule,
                 "_DEPCHECK=" + " ".join(names), "_depcheck_vars"],
                cwd=os.path.dirname(path), env=env, capture_output=True,
                text=True, timeout=30)
        except (OSError, subprocess.TimeoutExpired):
            return {}
        vals = {}
        for ln in r.stdout.split("\n"):
            if ln.startswith("_DEPCHECK "):
                nm, _, v = ln[10:].partition("=")
                vals[nm] = v
        return vals

    def expand_make(self, code):
        def one(m):
            inner = m.group(1) or m.group(2)
            if inner is None:
                return "$MK"
            if inner in self.make_vars:
                return self.make_vars[inner]
            return "$MK"
        code = code.replace("$$", "\0")
        # $(NAME) / ${NAME}; $(func ...) and automatic variables are opaque
        code = re.sub(r"\$\(([A-Za-z_][A-Za-z0-9_]*)\)|"
                      r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}|\$[@<^*?%+|]", one,
                      code)
        while True:
            m = re.search(r"\$\(", code)
            if not m:
                break
            depth, j = 1, m.end()
            while j < len(code) and depth:
                depth += {"(": 1, ")": -1}.get(code[j], 0)
                j += 1
            code = code[:m.start()] + "$MK" + code[j:]
        return code.replace("\0", "$")


# ---------------------------------------------------------------------------
# Debian

def make_lists(path):
    """{VAR: [(package, line)]} for every *PACKAGES variable."""
    lists = {}
    lines = open(path, encoding="utf-8", errors="replace").read().split("\n")
    k = 0
    while k < len(lines):
        start = k
        logical = lines[k]
        while logical.endswith("\\") and k + 1 < len(lines):
            k += 1
            logical = logical[:-1] + " " + lines[k]
        k += 1
        m = re.match(r"^\s*([A-Z0-9_]*PACKAGES)\s*(:=|::=|\?=|\+=|=)(.*)$",
                     logical.split("#", 1)[0])
        if not m:
            continue
        var, op, value = m.groups()
        if op != "+=":
            lists[var] = []
        for p in value.split():
            if "$" not in p:
                lists.setdefault(var, []).append((p, start + 1))
    return lists


class Dpkg:
    def __init__(self):
        fmt = ("${Package}\\t${Essential}\\t${Priority}\\t${db:Status-Abbrev}"
               "\\t${Provides}\\t${Pre-Depends}\\t${Depends}\\n")
        out = subprocess.run(["dpkg-query", "-W", "-f", fmt],
                             capture_output=True, text=True).stdout
        self.installed, self.base = set(), set()
        self.provides, self.deps = {}, {}
        for ln in out.split("\n"):
            f = ln.split("\t")
            if len(f) < 7 or not f[3].startswith("ii"):
                continue
            pkg = f[0]
            self.installed.add(pkg)
            if f[1] == "yes" or f[2] == "required":
                self.base.add(pkg)
            for pv in self.split_deps(f[4]):
                for alt in pv:
                    self.provides.setdefault(alt, set()).add(pkg)
            self.deps[pkg] = self.split_deps(f[5]) + self.split_deps(f[6])
        self.owner_cache = {}

    @staticmethod
    def split_deps(field):
        groups = []
        for g in field.split(","):
            alts = []
            for a in g.split("|"):
                a = re.sub(r"\(.*?\)|\[.*?\]|<.*?>", "", a).strip()
                a = a.split(":")[0]
                if a:
                    alts.append(a)
            if alts:
                groups.append(alts)
        return groups

    def satisfiers(self, name):
        out = set()
        if name in self.installed:
            out.add(name)
        out |= self.provides.get(name, set())
        return out

    def closure(self, roots):
        """Installed packages that ROOTS bring in, with Depends and
        Pre-Depends (of an "a | b" group, the first alternative present)."""
        seen = set()
        todo = [p for r in roots for p in self.satisfiers(r)]
        while todo:
            p = todo.pop()
            if p in seen:
                continue
            seen.add(p)
            for alts in self.deps.get(p, []):
                for a in alts:
                    s = self.satisfiers(a)
                    if s:
                        todo.extend(s)
                        break
        return seen

    def load_owners(self, paths):
        """One dpkg -S over every path not looked up yet."""
        need = sorted(set(p for p in paths if p not in self.owner_cache))
        if not need:
            return
        for p in need:
            self.owner_cache[p] = set()
        out = subprocess.run(["dpkg", "-S"] + need, capture_output=True,
                             text=True).stdout
        for ln in out.split("\n"):
            m = re.match(r"diversion by (\S+) from: (/.*)$", ln)
            if m:
                pkgs, path = [m.group(1)], m.group(2)
            else:
                m = re.match(r"(.*?): (/.*)$", ln)
                if not m or ln.startswith("diversion") or \
                        ln.startswith("local diversion"):
                    continue
                pkgs = [x.strip().split(":")[0] for x in m.group(1).split(",")]
                path = m.group(2)
            if path in self.owner_cache:
                self.owner_cache[path].update(pkgs)


def aliases(p):
    """The /usr-merged twins of p (/bin/x <-> /usr/bin/x, ...)."""
    out = []
    for short in ("/bin", "/sbin", "/lib", "/lib64", "/lib32", "/libx32"):
        if p.startswith(short + "/"):
            out.append("/usr" + p)
        elif p.startswith("/usr" + short + "/"):
            out.append(p[4:])
    return out


def chain(p):
    """p, its twins, then each link it goes through, in order."""
    out, depth = [], 0
    while p and depth < 12:
        out.append(p)
        out.extend(aliases(p))
        depth += 1
        if os.path.islink(p):
            p = os.path.normpath(os.path.join(os.path.dirname(p),
                                              os.readlink(p)))
        else:
            r = os.path.realpath(p)
            p = r if r != p else None
    seen, uniq = set(), []
    for q in out:
        if q not in seen:
            seen.add(q)
            uniq.append(q)
    return uniq


def which(name, path):
    for d in path.split(":"):
        f = os.path.join(d, name)
        if os.path.isfile(f) and os.access(f, os.X_OK):
            return f
    return None


def resolve_modules(names):
    """{name: file or 'built-in' or None} as /usr/bin/python3 -I sees it."""
    code = (
        "import importlib.util, json, sys\n"
        "out = {}\n"
        "for n in sys.argv[1:]:\n"
        "    try:\n"
        "        s = importlib.util.find_spec(n)\n"
        "    except Exception:\n"
        "        s = None\n"
        "    if s is None:\n"
        "        out[n] = None\n"
        "    elif s.origin in (None, 'namespace') and "
        "s.submodule_search_locations:\n"
        "        out[n] = list(s.submodule_search_locations)[0]\n"
        "    else:\n"
        "        out[n] = s.origin\n"
        "print(json.dumps(out))\n")
    if not names:
        return {}
    try:
        r = subprocess.run([PYTHON, "-I", "-c", code] + sorted(names),
                           capture_output=True, text=True, cwd="/",
                           env={"PATH": DEBIAN_PATH, "LC_ALL": "C"})
        return json.loads(r.stdout)
    except (OSError, ValueError):
        return {n: None for n in names}


# ---------------------------------------------------------------------------

def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--root", default=os.path.dirname(os.path.dirname(here)),
                    help="the repository (default: the one holding this file)")
    ap.add_argument("--path", default=DEBIAN_PATH,
                    help="the PATH programs resolve on (default: Debian's)")
    ap.add_argument("-v", "--verbose", action="store_true")
    a = ap.parse_args(argv)
    root = os.path.abspath(a.root)
    mk = os.path.join(root, "Makefile")
    if not os.path.isfile(mk):
        print("depcheck: %s: no Makefile" % root, file=sys.stderr)
        return 2

    col = Collector(root)
    g = lambda pat: sorted(glob.glob(os.path.join(root, pat)))
    for f in g("tests/*.sh") + g("tests/lib/*.sh") + g("perf/*.sh") + \
            g("tools/*.sh") + g(".ci/run"):
        col.shell_file(f)
    for f in g("tests/lib/*.py") + g("perf/*.py"):
        col.python_file(f)
    for f in g("tests/*.c"):
        col.c_file(f)
    col.makefile(mk)

    probs = Problems()
    dp = Dpkg()
    lists = make_lists(mk)
    everywhere, perf_only = set(), set()
    for var, pkgs in lists.items():
        for p, line in pkgs:
            (perf_only if var == "PERF_PACKAGES" else everywhere).add(p)
            if var != "PERF_PACKAGES" and not dp.satisfiers(p):
                probs.add("Makefile", line, "package", p,
                          "in %s but not installed (make test installs the "
                          "lists first: a typo, or no such package?)" % var)
    allowed = dp.closure(dp.base | everywhere)
    allowed_perf = dp.closure(dp.base | everywhere | perf_only)
    base_only = dp.closure(dp.base)

    def verdict(file, owners):
        """None when an owner is allowed for FILE, else why not."""
        ok = allowed_perf if file.startswith("perf/") else allowed
        if owners & ok:
            return None
        pk = ", ".join(sorted(owners))
        if owners & allowed_perf:
            return ("from %s, which only PERF_PACKAGES brings (perf/ "
                    "scripts only)" % pk)
        names = sorted(v for v in lists
                       if v != "PERF_PACKAGES" or file.startswith("perf/"))
        return ("from %s, which is neither in the Makefile's %s (nor what "
                "they depend on) nor Essential/required"
                % (pk, "/".join(names) or "lists"))

    def owner_of(path):
        for q in chain(path):
            if dp.owner_cache.get(q):
                return dp.owner_cache[q]
        return set()

    def optional(u):
        return u.name in col.optional.get(u.file, {})

    # resolve everything first, then one dpkg -S
    prog_file = {}
    for u in col.programs:
        if u.name not in prog_file:
            prog_file[u.name] = u.name if u.name.startswith("/") \
                else which(u.name, a.path)
    mods = resolve_modules({u.name for u in col.modules
                            if u.kind == "module"})
    want = []
    for f in list(prog_file.values()) + [u.name for u in col.paths] + \
            [m for m in mods.values() if m and m.startswith("/")]:
        if f:
            want.extend(chain(f))
    dp.load_owners(want)

    used = {}
    report = []
    for u in col.programs:
        used.setdefault(u.file, set()).add(u.name)
        f = prog_file[u.name]
        if optional(u):
            report.append((u.name, "optional", f or "absent"))
            continue
        if not f or not os.path.exists(f):
            probs.add(u.file, u.line, "program", u.name,
                      "not found on Debian's PATH (%s)" % a.path
                      if not u.name.startswith("/") else "does not exist")
            continue
        owners = owner_of(f)
        if not owners:
            probs.add(u.file, u.line, "program", u.name,
                      "resolves to %s, which no Debian package owns" % f)
            continue
        why = verdict(u.file, owners)
        if why:
            probs.add(u.file, u.line, "program", u.name, "%s (%s)" % (why, f))
        report.append((u.name, "program", ",".join(sorted(owners))))
    for u in col.paths:
        used.setdefault(u.file, set()).add(u.name)
        if optional(u):
            continue
        if not os.path.exists(u.name):
            probs.add(u.file, u.line, "path", u.name,
                      "does not exist" + (" (a dangling link)"
                                          if os.path.islink(u.name) else ""))
            continue
        owners = owner_of(u.name)
        if not owners:
            probs.add(u.file, u.line, "path", u.name,
                      "no Debian package owns it")
            continue
        why = verdict(u.file, owners)
        if why:
            probs.add(u.file, u.line, "path", u.name, why)
        report.append((u.name, "path", ",".join(sorted(owners))))
    for u in col.modules:
        if u.kind == "syntax":
            probs.add(u.file, u.line, "python", "code",
                      "does not parse: " + u.name)
            continue
        used.setdefault(u.file, set()).add(u.name)
        if optional(u):
            report.append((u.name, "optional module", mods.get(u.name)
                           or "absent"))
            continue
        f = mods.get(u.name)
        if f is None:
            probs.add(u.file, u.line, "module", u.name,
                      "%s -I cannot import it" % PYTHON)
            continue
        if not f.startswith("/"):       # built-in / frozen: in python3.X
            report.append((u.name, "module", f))
            continue
        owners = owner_of(f)
        if not owners:
            probs.add(u.file, u.line, "module", u.name,
                      "%s, which no Debian package owns" % f)
            continue
        why = verdict(u.file, owners)
        if why:
            probs.add(u.file, u.line, "module", u.name, "%s (%s)" % (why, f))
        report.append((u.name, "module", ",".join(sorted(owners))))
    for file, decl in col.optional.items():
        for name, line in decl.items():
            if name not in used.get(file, set()):
                probs.add(file, line, "optional", name,
                          "declared optional but never used in this file")

    if a.verbose:
        for name, kind, pk in sorted(set(report)):
            note = "" if kind != "program" or \
                not set(pk.split(",")) - base_only else "  (listed)"
            pks = pk.split(",")
            if len(pks) > 3:
                pk = ",".join(pks[:3]) + ",... (%d packages)" % len(pks)
            print("  %-16s %-40s %s%s" % (kind, name, pk, note))
    lines = probs.lines()
    for ln in lines:
        print(ln)
    print("deps: %d programs, %d paths, %d modules checked, %d problems"
          % (len({u.name for u in col.programs}),
             len({u.name for u in col.paths}),
             len({u.name for u in col.modules if u.kind == "module"}),
             len(lines)))
    return 1 if lines else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
