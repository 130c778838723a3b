"""The documentation stays navigable and true to the code.

* README.md stays short (at most 160 lines) and keeps the CI's install-and-test command verbatim;
* every relative link in README.md and docs/**/*.md (api/, dev/ included) points to an existing file,
  and every ``#anchor`` to a heading of that file (GitHub's anchor rules);
* every ``python -m X`` named there is an importable module and every ``python path/to/x.py`` an
  existing script;
* every public name of ``safe_joints``, ``envs`` and the ``train`` modules appears in the API pages
  docs/api/*.md, and every signature they show has the code's parameters (names, kinds, defaults):
  the ``python`` blocks against :func:`inspect.signature`, ``train``'s inline ``name(params)`` spans
  (docs/api/train.md) against the source;
* no API page is longer than 400 lines, and docs/index.md links every page of docs/.

Nothing here imports torch or Stable-Baselines3: ``train``'s ``__all__`` lists are read from the
source with :mod:`ast`.
"""

from __future__ import annotations

import ast
import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").rglob("*.md"))
API = sorted((ROOT / "docs" / "api").glob("*.md"))
PAGES = [README, *DOCS]
MAX_API_PAGE_LINES = 400
MAX_README_LINES = 160
TRAIN_MODULES = ("config", "make", "ppo", "evaluate", "compare", "callbacks", "plots", "quickstart")

_FENCE = re.compile(r"^[ \t]*(```|~~~).*?^[ \t]*\1[ \t]*$", re.MULTILINE | re.DOTALL)
_CODE_SPAN = re.compile(r"(`+)(.+?)\1", re.DOTALL)
_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_HEADING = re.compile(r"^(#{1,6})[ \t]+(.+?)[ \t]*#*[ \t]*$", re.MULTILINE)
_PYTHON_M = re.compile(r"\bpython3?\s+-m\s+([A-Za-z_](?:[\w.]*\w)?)")
_PYTHON_SCRIPT = re.compile(r"\bpython3?\s+([\w./-]+\.py)\b")


def _text(path: Path) -> str:
    return path.read_text(encoding="utf-8")


def _prose(text: str) -> str:
    """The text without fenced code blocks (their ``#`` lines are not headings, ``[..](..)`` not links)."""
    return _FENCE.sub("", text)


def github_anchor(heading: str) -> str:
    """GitHub's anchor of a heading: code and link markup dropped, lower case, punctuation (``*`` too)
    dropped, spaces to ``-``."""
    text = _CODE_SPAN.sub(lambda m: m.group(2), heading)
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", text)  # links keep their text
    text = text.strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """Every heading anchor of a Markdown file (repeated headings get ``-1``, ``-2``, ...)."""
    seen: dict[str, int] = {}
    out = set()
    for match in _HEADING.finditer(_prose(_text(path))):
        slug = github_anchor(match.group(2))
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        out.add(slug if count == 0 else f"{slug}-{count}")
    return out


def links(path: Path) -> list[str]:
    prose = _CODE_SPAN.sub("", _prose(_text(path)))
    return _LINK.findall(prose)


def _mentions(text: str) -> tuple[set[str], set[str]]:
    modules = set(_PYTHON_M.findall(text))
    scripts = set(_PYTHON_SCRIPT.findall(text))
    return modules, scripts


def _all_from_source(path: Path) -> list[str]:
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "__all__" for t in node.targets):
            return list(ast.literal_eval(node.value))
    return []


# ---------------------------------------------------------------------------------------------- tests
def _page_id(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def test_docs_pages_exist():
    names = {path.relative_to(ROOT / "docs").as_posix() for path in DOCS}
    required = {"index.md", "results.md", "theory.md", "training.md", "dependencies.md", "architecture.md",
                "api/README.md", "api/core.md", "api/engine.md", "api/gym.md", "api/envs.md", "api/train.md",
                "dev/investigations/README.md"}
    assert required <= names, sorted(required - names)
    assert not (ROOT / "docs" / "api.md").exists(), "the API reference is docs/api/, one page per package"
    assert not (ROOT / "docs" / "notes").exists(), "the development notes are docs/dev/"


def test_api_pages_are_short():
    long = [f"{_page_id(p)}: {n} lines" for p in API if (n := len(_text(p).splitlines())) > MAX_API_PAGE_LINES]
    assert not long, f"API pages must have at most {MAX_API_PAGE_LINES} lines: {long}"


def test_index_links_every_page():
    index = ROOT / "docs" / "index.md"
    linked = {(index.parent / target.partition("#")[0]).resolve() for target in links(index)
              if not re.match(r"^[a-z][a-z0-9+.-]*:", target) and target.partition("#")[0]}
    unlinked = [_page_id(p) for p in DOCS if p != index and p.resolve() not in linked]
    assert not unlinked, f"docs/index.md must link every docs page. Missing: {unlinked}"
    assert any(target.startswith("docs/index.md") for target in links(README)), "README.md must link docs/index.md"


def test_readme_is_short():
    lines = _text(README).splitlines()
    assert len(lines) <= MAX_README_LINES, f"README.md has {len(lines)} lines, at most {MAX_README_LINES}"


def test_readme_keeps_the_ci_test_command():
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    command = [line for line in ci if line.startswith("python3 -m venv")]
    assert len(command) == 1, ".ci/run must hold one install-and-test command line"
    assert command[0] in _text(README).splitlines(), "README.md must show .ci/run's command verbatim"


def test_readme_starts_with_the_quick_start():
    headings = [m.group(2) for m in _HEADING.finditer(_prose(_text(README))) if len(m.group(1)) == 2]
    assert headings[:1] == ["Quick start"], f"the first section must be the quick start. Got: {headings[:3]}"


def test_anchor_rules():
    assert github_anchor("The paper's experiments") == "the-papers-experiments"
    assert github_anchor("`SafeJointsWrapper`") == "safejointswrapper"
    assert github_anchor("train.safety_sweep") == "trainsafety_sweep"
    assert github_anchor("Train one run: `train.ppo`") == "train-one-run-trainppo"
    assert github_anchor("SAC/TD3") == "sactd3"
    assert github_anchor("Environments x disturbances sweep") == "environments-x-disturbances-sweep"


@pytest.mark.parametrize("page", PAGES, ids=_page_id)
def test_no_placeholders_or_duplicate_sections(page):
    text = _text(page)
    assert not re.search(r"\bTODO\b|\bTBD\b|to come\.", text), f"{_page_id(page)} has a placeholder"
    headings = re.findall(r"^#{1,6} (.+)$", text, re.M)
    repeated = sorted({h for h in headings if headings.count(h) > 1})
    assert not repeated, f"{_page_id(page)} repeats headings {repeated}"


@pytest.mark.parametrize("page", PAGES, ids=_page_id)
def test_relative_links_resolve(page):
    broken = []
    for target in links(page):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
            continue
        file_part, _, anchor = target.partition("#")
        path = (page.parent / file_part).resolve() if file_part else page
        if not path.exists():
            broken.append(f"{target}: no file {path.relative_to(ROOT) if ROOT in path.parents else path}")
            continue
        if anchor and path.suffix == ".md" and anchor not in anchors(path):
            broken.append(f"{target}: no heading with anchor #{anchor} in {path.name}")
    assert not broken, f"{_page_id(page)} has broken links:\n" + "\n".join(broken)


@pytest.mark.parametrize("page", PAGES, ids=_page_id)
def test_named_commands_exist(page, monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT))  # benchmarks.* run as modules from the repository root
    modules, scripts = _mentions(_text(page))
    missing = [m for m in sorted(modules) if importlib.util.find_spec(m) is None]
    missing += [s for s in sorted(scripts) if not (ROOT / s).is_file()]
    assert not missing, f"{_page_id(page)} names commands that do not exist: {missing}"


def _api_text() -> str:
    return "\n".join(_text(page) for page in API)


def test_api_mentions_every_public_name():
    import envs
    import safe_joints

    api = _api_text()
    public = {"safe_joints": safe_joints.__all__, "envs": envs.__all__}
    for module in TRAIN_MODULES:
        public[f"train.{module}"] = _all_from_source(ROOT / "train" / f"{module}.py")
    missing = [f"{module}.{name}" for module, names in public.items() for name in names
               if not re.search(rf"(?<!\w){re.escape(name)}(?!\w)", api)]
    assert not missing, f"docs/api/*.md must document every public name. Missing: {missing}"


_PY_BLOCK = re.compile(r"^```python\n(.*?)^```", re.MULTILINE | re.DOTALL)
_SIGNATURE = re.compile(r"^([A-Za-z_][\w.]*)\((.*)\)\s*(?:->.*)?$", re.DOTALL)


def _documented_signatures(text: str) -> list[tuple[str, str]]:
    """``(name, parameter list)`` of every ``python`` block of the API pages that is one signature."""
    out = []
    for block in _PY_BLOCK.findall(text):
        match = _SIGNATURE.match(" ".join(block.split()))
        if match:
            out.append((match.group(1), match.group(2)))
    return out


def _parameters(params: str) -> list[tuple[str, str, object]]:
    """``(name, kind, default)`` of a parameter list written as Python source."""
    args = ast.parse(f"def _f({params}): pass").body[0].args
    out = []
    positional = [*args.posonlyargs, *args.args]
    defaults = [None] * (len(positional) - len(args.defaults)) + list(args.defaults)
    for i, (arg, default) in enumerate(zip(positional, defaults)):
        kind = "POSITIONAL_ONLY" if i < len(args.posonlyargs) else "POSITIONAL_OR_KEYWORD"
        out.append((arg.arg, kind, "-" if default is None else ast.literal_eval(default)))
    if args.vararg:
        out.append((args.vararg.arg, "VAR_POSITIONAL", "-"))
    for arg, default in zip(args.kwonlyargs, args.kw_defaults):
        out.append((arg.arg, "KEYWORD_ONLY", "-" if default is None else ast.literal_eval(default)))
    if args.kwarg:
        out.append((args.kwarg.arg, "VAR_KEYWORD", "-"))
    return out


def test_api_signatures_match_the_code():
    import inspect

    import envs
    import safe_joints

    documented = _documented_signatures(_api_text())
    assert len(documented) >= 10, f"docs/api/*.md must show the signatures in python blocks. Got: {documented}"
    wrong = []
    for name, params in documented:
        head, *rest = name.split(".")
        module = safe_joints if hasattr(safe_joints, head) else envs
        obj = getattr(module, head)
        for attr in rest:
            obj = getattr(obj, attr)
        actual = [(p.name, p.kind.name, "-" if p.default is inspect.Parameter.empty else p.default)
                  for p in inspect.signature(obj).parameters.values()]
        if _parameters(params) != actual:
            wrong.append(f"{name}: documented {_parameters(params)}, code {actual}")
    assert not wrong, "docs/api/*.md signatures differ from the code:\n" + "\n".join(wrong)


def _call_parts(span: str) -> tuple[str, str] | None:
    """``(name, parameter list)`` of a code span ``name(params) [-> ...]``, parentheses balanced."""
    match = re.match(r"([A-Za-z_]\w*)\(", span)
    if not match:
        return None
    depth = 0
    for i in range(match.end() - 1, len(span)):
        depth += {"(": 1, ")": -1}.get(span[i], 0)
        if depth == 0:
            rest = span[i + 1:].strip()
            return (match.group(1), span[match.end():i]) if not rest or rest.startswith("->") else None
    return None


def _source_parameters(args: ast.arguments, skip_self: bool) -> list[tuple[str, str, str]]:
    """``(name, kind, default source)`` of a function's arguments, read from its AST."""
    positional = [*args.posonlyargs, *args.args]
    defaults = [None] * (len(positional) - len(args.defaults)) + list(args.defaults)
    out = [(a.arg, "positional" if i >= len(args.posonlyargs) else "positional-only",
            "-" if d is None else ast.unparse(d)) for i, (a, d) in enumerate(zip(positional, defaults))]
    if args.vararg:
        out.append((args.vararg.arg, "*args", "-"))
    out += [(a.arg, "keyword-only", "-" if d is None else ast.unparse(d))
            for a, d in zip(args.kwonlyargs, args.kw_defaults)]
    if args.kwarg:
        out.append((args.kwarg.arg, "**kwargs", "-"))
    return out[1:] if skip_self else out


def _dataclass_parameters(node: ast.ClassDef) -> list[tuple[str, str, str]]:
    """The ``__init__`` parameters of a dataclass: its annotated fields (``field(init=False)`` skipped)."""
    out = []
    for item in node.body:
        if not (isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name)):
            continue
        default = "-" if item.value is None else ast.unparse(item.value)
        factory = re.fullmatch(r"field\(default_factory=(dict|list)\)", default)
        if "init=False" in default:
            continue
        if factory:
            default = {"dict": "{}", "list": "[]"}[factory.group(1)]
        out.append((item.target.id, "positional", default))
    return out


def _train_callables(module: str) -> dict[str, list[tuple[str, str, str]]]:
    """Parameters of the top-level functions and classes of ``train/<module>.py``, from the source."""
    out = {}
    for node in ast.parse((ROOT / "train" / f"{module}.py").read_text(encoding="utf-8")).body:
        if isinstance(node, ast.FunctionDef):
            out[node.name] = _source_parameters(node.args, skip_self=False)
        elif isinstance(node, ast.ClassDef):
            init = next((n for n in node.body if isinstance(n, ast.FunctionDef) and n.name == "__init__"), None)
            if init is not None:
                out[node.name] = _source_parameters(init.args, skip_self=True)
            elif any("dataclass" in ast.unparse(d) for d in node.decorator_list):
                out[node.name] = _dataclass_parameters(node)
    return out


def test_train_signatures_match_the_code():
    train_part = _text(ROOT / "docs" / "api" / "train.md")
    sections = re.split(r"^## train\.(\w+)\n", train_part, flags=re.MULTILINE)[1:]
    checked, wrong = 0, []
    for module, body in zip(sections[0::2], sections[1::2]):
        callables = _train_callables(module)
        for span in (m.group(2) for m in _CODE_SPAN.finditer(body)):
            parts = _call_parts(" ".join(span.split()))
            if parts is None or parts[0] not in callables:
                continue
            name, params = parts
            documented = _source_parameters(ast.parse(f"def _f({params}): pass").body[0].args, skip_self=False)
            checked += 1
            if documented != callables[name]:
                wrong.append(f"train.{module}.{name}: documented {documented}, code {callables[name]}")
    assert checked >= 20, f"docs/api/train.md must show train's signatures. Checked only {checked}"
    assert not wrong, "docs/api/train.md signatures differ from the code:\n" + "\n".join(wrong)


# ------------------------------------------------------------------ documented command lines and their flags
# Every ``python -m <module> ...`` / ``python <path>.py ...`` line of the docs (code spans and code blocks of
# README.md and docs/**/*.md; the module docstrings of examples/, benchmarks/ (speed/, safety/),
# docs/dev/investigations/ and train/, and their module-level strings such as the ``EXAMPLES`` that ``--help``
# prints) uses only flags that the command's argparse parser
# accepts. The parsers are built in one subprocess (the examples import Stable-Baselines3, and no test may put
# torch into this process): ``build_parser()`` where the command has it, else ``main`` up to its
# ``parse_args`` call, which is intercepted, so that nothing runs.
_COMMAND = re.compile(r"\bpython3?[ \t]+(?:-m[ \t]+([A-Za-z_][\w.]*\w)|([\w./-]+\.py))(?![\w.])")
# ``safe-joints <subcommand>`` and ``python -m train <subcommand>``: the module of train/__main__.py's SUBCOMMANDS
_SUBCOMMAND = re.compile(r"(?:(?<![\w-])safe-joints|\bpython3?[ \t]+-m[ \t]+train)[ \t]+([a-z][\w-]*)")


def subcommand_modules() -> dict[str, str]:
    """``{subcommand: train module}`` of ``safe-joints``, read from train/__main__.py's source."""
    for node in ast.parse((ROOT / "train" / "__main__.py").read_text(encoding="utf-8")).body:
        if isinstance(node, ast.AnnAssign) and getattr(node.target, "id", None) == "SUBCOMMANDS":
            return {name: f"train.{module}" for name, (module, _) in ast.literal_eval(node.value).items()}
    raise AssertionError("train/__main__.py must define SUBCOMMANDS")


_SHELL_OPERATOR = re.compile(r"^[();<>|&]+$")
_FLAG = re.compile(r"^(--[A-Za-z0-9][\w-]*)(?:=.*)?$")
COMMAND_SOURCES = [README, *DOCS, *(p for folder in ("examples", "benchmarks", "benchmarks/speed", "benchmarks/safety",
                                                   "docs/dev/investigations", "train")
                                    for p in sorted((ROOT / folder).glob("*.py")))]


def _code_pieces(path: Path) -> list[str]:
    """The code of a page: its fenced blocks and code spans; of a ``.py`` file, its module docstring and
    module-level strings."""
    text = _text(path)
    if path.suffix == ".py":
        body = ast.parse(text).body
        return [node.value.value for node in body if isinstance(node, (ast.Expr, ast.Assign))
                and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str)]
    return [m.group(0) for m in _FENCE.finditer(text)] + [m.group(2) for m in _CODE_SPAN.finditer(_prose(text))]


def _arguments(rest: str) -> list[str]:
    """Shell words of a command's arguments, up to a shell operator (``&&``, ``|``, ``;``, ``>``), a comment or
    the end of a reST literal (a word with a backquote)."""
    import shlex

    lexer = shlex.shlex(rest, posix=True, punctuation_chars=True)
    lexer.whitespace_split = True
    try:
        words = list(lexer)
    except ValueError:  # an unbalanced quote in prose: plain words
        words = rest.split()
    out = []
    for word in words:
        if _SHELL_OPERATOR.match(word) or word.startswith("#") or "`" in word:
            break
        out.append(word)
    return out


def documented_commands(piece: str) -> list[tuple[str, list[str]]]:
    """``(module or script path, flags)`` of every command line in ``piece`` (``\\`` continuations joined)
    whose module or script belongs to this repository."""
    out = []
    subcommands = subcommand_modules()
    for line in re.sub(r"\\[ \t]*\n[ \t]*", " ", piece).splitlines():
        matches = [m for m in _COMMAND.finditer(line) if m.group(1) != "train"] + list(_SUBCOMMAND.finditer(line))
        matches.sort(key=lambda m: m.start())
        for match, following in zip(matches, [*matches[1:], None]):
            if match.re is _SUBCOMMAND:
                # an unknown subcommand is kept as a target that names no module (test_documented_flags_exist)
                target = subcommands.get(match.group(1), f"safe-joints {match.group(1)}")
                words = _arguments(line[match.end():following.start() if following else None])
                out.append((target, [m.group(1) for word in words if (m := _FLAG.match(word))]))
                continue
            module, script = match.groups()
            target = module or script
            if not (ROOT / target.split(".")[0] if module else ROOT / target).exists():
                continue  # pytest, venv, pip: not ours
            words = _arguments(line[match.end():following.start() if following else None])
            flags = [m.group(1) for word in words if (m := _FLAG.match(word))]
            out.append((target, flags))
    return out


def _option_strings(target: str) -> list[str]:
    """The options that the parser of ``target`` (a module name or a script path) shows; runs in the
    subprocess of :func:`accepted_flags`. A script whose source never calls ``parse_args`` takes none."""
    import argparse
    import inspect
    import sys

    if target.endswith(".py"):
        path = ROOT / target
        sys.path.insert(0, str(path.parent))  # as ``python path/x.py`` does
        spec = importlib.util.spec_from_file_location(f"_documented_{path.stem}", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    else:
        module = importlib.import_module(target)
    if hasattr(module, "build_parser"):
        parser = module.build_parser()
    elif "parse_args" not in inspect.getsource(module):
        return []
    else:
        class ParsedError(Exception):  # carries the parser out of main, before it parses anything
            pass

        def intercept(self, *args, **kwargs):
            raise ParsedError(self)

        original = argparse.ArgumentParser.parse_known_args
        argparse.ArgumentParser.parse_known_args = intercept
        try:
            module.main(*([[]] if inspect.signature(module.main).parameters else []))
        except ParsedError as parsed:
            parser = parsed.args[0]
        else:
            raise AssertionError(f"{target}: main() returned without parsing arguments")
        finally:
            argparse.ArgumentParser.parse_known_args = original
    # a flag kept only to refuse it with a message (help=SUPPRESS, e.g. the old --wbar) is not documented
    return sorted(s for a in parser._actions if a.help != argparse.SUPPRESS for s in a.option_strings)


def _print_option_strings(targets: list[str]) -> None:
    import json

    print("\n" + json.dumps({target: _option_strings(target) for target in targets}))


def _all_documented_commands() -> list[tuple[str, str, list[str]]]:
    return [(path.relative_to(ROOT).as_posix(), target, flags)
            for path in COMMAND_SOURCES for piece in _code_pieces(path) for target, flags in documented_commands(piece)]


_ACCEPTED: dict[str, set[str]] = {}


def accepted_flags(targets: set[str]) -> dict[str, set[str]]:
    """``{target: its options}``, all targets in one subprocess, cached for the test session."""
    import json
    import os
    import subprocess
    import sys

    todo = sorted(targets - _ACCEPTED.keys())
    if todo:
        code = ("import sys; sys.path.insert(0, 'tests'); import test_docs; "
                "test_docs._print_option_strings(sys.argv[1:])")
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
        done = subprocess.run([sys.executable, "-c", code, *todo], cwd=ROOT, env=env, capture_output=True,
                              text=True, timeout=300)
        assert done.returncode == 0, f"building the parsers of {todo} failed:\n{done.stderr[-3000:]}"
        _ACCEPTED.update({t: set(flags) for t, flags in json.loads(done.stdout.splitlines()[-1]).items()})
    return {t: _ACCEPTED[t] for t in targets}


def test_documented_commands_are_found():
    piece = ("```bash\n$ python -m train.run --algo sac \\\n    --env X --wrapper dq_max=1 && python -m pytest -q\n"
             "python docs/dev/investigations/panda_ctrlrange_check.py --steps 10   # --not-a-flag\n"
             "python -m train.evaluate RUN --stress '{type: action_delay, delay: 1}' --episodes=5 > out.txt\n```\n"
             "``python -m train.ppo --seed 1`` is ``python -m train.run --algo ppo``")
    assert documented_commands(piece) == [
        ("train.run", ["--algo", "--env", "--wrapper"]),
        ("docs/dev/investigations/panda_ctrlrange_check.py", ["--steps"]),
        ("train.evaluate", ["--stress", "--episodes"]),
        ("train.ppo", ["--seed"]),
        ("train.run", ["--algo"]),
    ]
    assert ("README.md", "train.quickstart", []) in _all_documented_commands()


def test_documented_subcommands_are_found():
    piece = ("```bash\n$ safe-joints train --algo sac \\\n    --env X && safe-joints sweep --envs A,B --steps 10\n"
             "python -m train calibrate --out runs/c | tee log   # --not-a-flag\n```\n"
             "``safe-joints video --shadows --size 64`` and ``python -m train.evaluate RUN --episodes 5``, "
             "the ``safe-joints`` command, ``safe-joints nosuch --x 1``")
    assert documented_commands(piece) == [
        ("train.run", ["--algo", "--env"]),
        ("train.safety_sweep", ["--envs", "--steps"]),
        ("train.calibrate", ["--out"]),
        ("train.video_compare", ["--shadows", "--size"]),
        ("train.evaluate", ["--episodes"]),
        ("safe-joints nosuch", ["--x"]),
    ]
    assert ("README.md", "train.quickstart", []) in _all_documented_commands()


def test_documented_flags_exist():
    commands = _all_documented_commands()
    unknown = sorted({f"{source}: {target}" for source, target, _ in commands if target.startswith("safe-joints ")})
    assert not unknown, f"documented commands name subcommands that safe-joints lacks: {unknown}"
    assert len(commands) >= 40, f"expected the docs' command lines. Found only {len(commands)}"
    accepted = accepted_flags({target for _, target, _ in commands})
    assert {"--wbar-fraction", "--wrapper", "--help"} <= accepted["train.run"], accepted["train.run"]
    assert "--wbar" not in accepted["train.run"], "a flag that only refuses itself is not one to document"
    wrong = sorted({f"{source}: {target} has no flag {flag}"
                    for source, target, flags in commands for flag in flags if flag not in accepted[target]})
    assert not wrong, "documented commands use flags their parsers do not accept:\n" + "\n".join(wrong)


GUIDED_COMMANDS = ("train.run", "train.evaluate", "train.compare", "train.quickstart", "train.plots",
                   "train.safety_sweep", "train.reproduce_paper", "train.calibrate")


def test_training_guide_names_every_flag():
    """docs/training.md describes every flag of the training commands (train.video_compare's are in
    docs/dev/video.md)."""
    guide = _text(ROOT / "docs" / "training.md")
    accepted = accepted_flags(set(GUIDED_COMMANDS))
    missing = sorted(f"{command} {flag}" for command in GUIDED_COMMANDS for flag in accepted[command]
                     if flag not in ("-h", "--help") and not re.search(rf"{re.escape(flag)}(?![\w-])", guide))
    assert not missing, f"docs/training.md must describe every flag. Missing: {missing}"
