"""The docs stay true: every relative link and image in README.md, docs/*.md, bench/README.md and
weights/MODEL_CARD.md resolves (anchors included), every repository path their code names exists, and every command
their code shows (`ptt <subcommand>`, `.venv/bin/<tool>`, `.venv/bin/python bench/x.py`, `make <target>`) exists and
answers --help with exit 0. Each distinct command runs once; the runs share a cache and go in parallel."""
import os
import re
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / 'README.md', *sorted((ROOT / 'docs').glob('*.md')), ROOT / 'bench' / 'README.md',
        ROOT / 'weights' / 'MODEL_CARD.md']
BIN = ROOT / '.venv' / 'bin' if (ROOT / '.venv' / 'bin').is_dir() else Path(sys.executable).parent
HELP_TIMEOUT_S = 300

# -- markdown ----------------------------------------------------------------------------------------------------

FENCE = re.compile(r'^ {0,3}(`{3,}|~{3,})')
INLINE = re.compile(r'(`+)(.+?)\1', re.S)
LINK = re.compile(r'!?\[(?:[^\[\]]|\[[^\[\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+"[^"]*")?\s*\)')
REFERENCE = re.compile(r'^ {0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+"[^"]*")?\s*$', re.M)
HTML = re.compile(r'<(?:img|a|source)\b[^>]*\b(?:src|href)\s*=\s*"([^"]+)"', re.I)


def split_code(text):
    """(prose with the code taken out, [code text]) of a markdown document: fenced and indented blocks, inline code."""
    prose, code, block = [], [], None
    fence = None
    previous_blank = True
    for line in text.split('\n'):
        if fence:
            if re.match(r'^ {0,3}' + re.escape(fence[0]) + '{' + str(len(fence)) + r',}\s*$', line):
                code.append('\n'.join(block))
                fence, block = None, None
            else:
                block.append(line)
            continue
        opening = FENCE.match(line)
        if opening:
            fence, block = opening.group(1), []
            previous_blank = False
            continue
        if (line.startswith('    ') or line.startswith('\t')) and line.strip() and previous_blank:
            code.append(line.strip())   # an indented code line; consecutive ones each follow the one before
            continue
        previous_blank = not line.strip()
        prose.append(line)
    if block:
        code.append('\n'.join(block))
    paragraphs = '\n'.join(prose).split('\n\n')
    kept = []
    for paragraph in paragraphs:
        code.extend(m.group(2).replace('\n', ' ') for m in INLINE.finditer(paragraph))
        kept.append(INLINE.sub(' ', paragraph))
    return '\n\n'.join(kept), code


def slug(heading):
    """GitHub's anchor of a heading."""
    text = re.sub(r'!?\[([^\]]*)\]\([^)]*\)', r'\1', heading)          # links: their text
    text = re.sub(r'[^\w\- ]', '', text.strip().lower())                 # punctuation, backticks, stars go
    return text.replace(' ', '-')


def anchors(path):
    """The anchors of a markdown file's headings (duplicates get -1, -2, ... as on GitHub)."""
    prose, _ = split_code(path.read_text(encoding='utf-8'))
    seen, result = {}, set()
    for match in re.finditer(r'^ {0,3}#{1,6}\s+(.+?)\s*#*\s*$', prose, re.M):
        base = slug(match.group(1))
        n = seen.get(base, 0)
        result.add(base if n == 0 else f'{base}-{n}')
        seen[base] = n + 1
    return result


def link_targets(text):
    prose, _ = split_code(text)
    return [m.group(1) for pattern in (LINK, REFERENCE, HTML) for m in pattern.finditer(prose)]


def broken_links(path):
    """Every relative link or image of `path` whose file (or anchor) does not exist: ['target (why)']."""
    problems = []
    for target in link_targets(path.read_text(encoding='utf-8')):
        if re.match(r'^[a-z][a-z0-9+.-]*:', target, re.I) or target.startswith('//'):
            continue   # http:, https:, mailto: ...: not ours to check
        file_part, _, anchor = target.partition('#')
        resolved = (path.parent / file_part).resolve() if file_part else path
        if not resolved.exists():
            problems.append(f'{target} (no such file: {resolved})')
        elif anchor and resolved.suffix == '.md' and anchor.lower() not in anchors(resolved):
            problems.append(f'{target} (no heading #{anchor} in {resolved.name})')
    return problems


# -- commands ----------------------------------------------------------------------------------------------------

WORD = r'[a-z][a-z0-9_-]*'
PTT = re.compile(r'(?:^|(?<=[\s;&|(]))(?:\.venv/bin/)?ptt[ \t]+(' + WORD + r')(?:[ \t]+(' + WORD + r'))?', re.M)
TOOL = re.compile(r'(?:^|(?<=[\s;&|(]))\.venv/bin/([\w.+-]+)((?:[ \t]+[^\s;&|]+)*)', re.M)
MAKE = re.compile(r'(?:^|(?<=[\s;&|(]))make[ \t]+(' + WORD + r')', re.M)
REPO_DIRS = ('bench', 'config', 'docs', 'weights', 'scripts', 'launch', 'ptt_ros', 'test', 'training_state',
             'interfaces', 'resource')
PATH = re.compile(r'(?:^|(?<=[\s(=\'"]))((?:\.\./)*(?:' + '|'.join(REPO_DIRS) + r')/[\w./*<>{}-]*)')
OUTPUT_FLAGS = ('--json', '--out', '--png', '--plot', '--fit', '--reference', '--out-dir')


def command_mentions(code):
    """{(command words...): {next word or None}} for the commands in a code text. A command is what runs with
    --help: ('ptt', 'eval'), ('.venv/bin/python', 'bench/x.py'), ('.venv/bin/register_node',), ...; the next word
    counts only where the command has subcommands (`ptt bag from-kitti`, `scripts/map_tile.py build`)."""
    found = {}
    for m in PTT.finditer(code):
        found.setdefault(('ptt', m.group(1)), set()).add(m.group(2))
    for m in TOOL.finditer(code):
        tool, args = m.group(1), m.group(2).split()
        if tool == 'ptt':
            continue   # PTT above
        if tool.startswith('python'):
            if len(args) >= 2 and args[0] == '-m':
                found.setdefault((f'.venv/bin/{tool}', '-m', args[1]), set()).add(None)
            elif args and args[0].endswith('.py'):
                nxt = args[1] if len(args) > 1 and re.fullmatch(WORD, args[1]) else None
                found.setdefault((f'.venv/bin/{tool}', args[0]), set()).add(nxt)
            else:
                found.setdefault((f'.venv/bin/{tool}',), set()).add(None)
        else:
            found.setdefault((f'.venv/bin/{tool}',), set()).add(None)
    return found


def make_targets(code):
    return {m.group(1) for m in MAKE.finditer(code)}


def repository_paths(code, doc):
    """Repository paths named in a code text that are inputs (not outputs after --json, --out, ...), resolved."""
    paths = []
    for m in PATH.finditer(code):
        token = m.group(1).rstrip('.,:;')
        if any(c in token for c in '*<>{}') or code[:m.start()].rstrip().endswith(OUTPUT_FLAGS):
            continue
        resolved = ((doc.parent if token.startswith('../') else ROOT) / token).resolve()
        if resolved.is_relative_to(ROOT):
            paths.append((token, resolved))
    return paths


def executable(word):
    if word == 'ptt':
        return str(BIN / 'ptt')
    if word.startswith('.venv/bin/'):
        return str(BIN / word[len('.venv/bin/'):])
    return word


class HelpRuns:
    """Each distinct `command --help` once: (returncode, output)."""

    def __init__(self):
        self._results, self._lock = {}, threading.Lock()

    def run(self, command):
        with self._lock:
            if command in self._results:
                return self._results[command]
        argv = [executable(command[0]), *command[1:], '--help']
        try:
            done = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=HELP_TIMEOUT_S,
                                  env=dict(os.environ, COLUMNS='120'))
            result = (done.returncode, done.stdout + done.stderr)
        except FileNotFoundError as err:
            result = (127, str(err))
        except subprocess.TimeoutExpired:
            result = (124, f'no answer in {HELP_TIMEOUT_S} s')
        with self._lock:
            self._results[command] = result
        return result

    def prefetch(self, commands, workers=4):
        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(self.run, commands))


HELP = HelpRuns()


def subcommands(help_text):
    """The subcommands a parser lists, where its usage ends in `{a,b} ...` or `COMMAND ...`; None otherwise."""
    usage = ' '.join(help_text.split('\n\n')[0].split())
    ending = re.search(r'(\{[^}]*\}|[A-Z][A-Z_]*) \.\.\.$', usage)
    if not ending:
        return None
    if ending.group(1).startswith('{'):
        return set(ending.group(1)[1:-1].split(','))
    section = help_text.split('positional arguments:', 1)[-1].split('\n\n')[0]
    return set(re.findall(r'^    ([a-z][\w-]*)', section, re.M))


def command_problems(command, next_words):
    """What is wrong with a command the docs show: [] when it and the subcommands named after it answer --help."""
    rc, output = HELP.run(command)
    shown = ' '.join(command)
    if rc != 0:
        return [f'`{shown} --help` exits {rc}: {output.strip()[-300:]}']
    choices = subcommands(output)
    problems = []
    for word in sorted(w for w in next_words if w) if choices is not None else []:
        if word not in choices:
            problems.append(f'`{shown} {word}`: {word!r} is not one of its subcommands {sorted(choices)}')
            continue
        rc, output = HELP.run(command + (word,))
        if rc != 0:
            problems.append(f'`{shown} {word} --help` exits {rc}: {output.strip()[-300:]}')
    return problems


def makefile_targets():
    return set(re.findall(r'^([\w.-]+)\s*:(?!=)', (ROOT / 'Makefile').read_text(), re.M))


# -- what the docs hold ------------------------------------------------------------------------------------------

def shown(doc):
    return doc.relative_to(ROOT).as_posix() if doc.is_relative_to(ROOT) else str(doc)


def collect(docs):
    """What the docs' code holds: {command: {doc: next words}}, {make target: docs}, [(doc, path, resolved)]."""
    commands, targets, paths = {}, {}, []
    for doc in docs:
        _, code = split_code(doc.read_text(encoding='utf-8'))
        for text in code:
            for command, words in command_mentions(text).items():
                commands.setdefault(command, {}).setdefault(shown(doc), set()).update(words)
            for target in make_targets(text):
                targets.setdefault(target, set()).add(shown(doc))
            paths.extend((shown(doc), token, resolved) for token, resolved in repository_paths(text, doc))
    return commands, targets, paths


COMMANDS, MAKE_TARGETS, PATHS = collect(DOCS)


@pytest.fixture(scope='module')
def help_runs():
    HELP.prefetch(sorted(COMMANDS))
    return HELP


def test_the_docs_are_found_and_hold_commands():
    assert all(doc.exists() for doc in DOCS), [str(d) for d in DOCS if not d.exists()]
    assert len(DOCS) >= 6
    names = {' '.join(c) for c in COMMANDS}
    assert {'ptt register', 'ptt eval', 'ptt train', '.venv/bin/python bench/confidence.py'} <= names, names
    assert {'demo', 'test'} <= set(MAKE_TARGETS)


@pytest.mark.parametrize('doc', DOCS, ids=shown)
def test_links_resolve(doc):
    assert broken_links(doc) == []


def test_repository_paths_exist():
    missing = [f'{doc}: {token}' for doc, token, resolved in PATHS if not resolved.exists()]
    assert missing == []


def test_make_targets_exist():
    targets = makefile_targets()
    missing = {t: sorted(docs) for t, docs in MAKE_TARGETS.items() if t not in targets}
    assert missing == {}


@pytest.mark.slow   # a few seconds a bench script; the other commands well under one
@pytest.mark.parametrize('command', sorted(COMMANDS), ids=' '.join)
def test_a_command_answers_help(command, help_runs):
    words = set().union(*COMMANDS[command].values())
    assert command_problems(command, words) == [], f'shown in {sorted(COMMANDS[command])}'


# -- the checker itself ------------------------------------------------------------------------------------------

def test_the_checker_finds_broken_links_and_commands(tmp_path):
    (tmp_path / 'there.md').write_text('# A heading\n\ntext\n')
    page = tmp_path / 'page.md'
    page.write_text('\n'.join([
        '# Page', '',
        'Good: [there](there.md), [its heading](there.md#a-heading), [here](#page), [web](https://example.org).',
        'Broken: [gone](missing.md), ![no picture](pics/none.png), [bad anchor](there.md#no-such-heading).',
        'Not a link: `[x](inside-code.md)`.', '',
        '```bash',
        'ptt frobnicate --out x',
        'ptt bag no-such-action',
        '.venv/bin/no-such-tool --flag',
        'ptt eval seq07 --out runs/x',
        'make no-such-target',
        '```', '',
        '    .venv/bin/python bench/no_such_bench.py --json out.json', '',
    ]))
    problems = broken_links(page)
    assert len(problems) == 3, problems
    assert any('missing.md' in p for p in problems)
    assert any('pics/none.png' in p for p in problems)
    assert any('#no-such-heading' in p for p in problems)

    commands, targets, _ = collect([page])
    assert set(commands) == {('ptt', 'frobnicate'), ('ptt', 'bag'), ('.venv/bin/no-such-tool',), ('ptt', 'eval'),
                             ('.venv/bin/python', 'bench/no_such_bench.py')}
    words = lambda c: set().union(*commands[c].values())   # noqa: E731
    assert command_problems(('ptt', 'frobnicate'), words(('ptt', 'frobnicate')))
    assert command_problems(('.venv/bin/no-such-tool',), {None})
    assert command_problems(('.venv/bin/python', 'bench/no_such_bench.py'), {None})
    bag = command_problems(('ptt', 'bag'), words(('ptt', 'bag')))
    assert len(bag) == 1 and 'no-such-action' in bag[0], bag
    assert command_problems(('ptt', 'eval'), words(('ptt', 'eval'))) == []          # 'seq07' is an argument
    assert command_problems(('ptt', 'bag'), {'from-kitti', None}) == []
    assert 'no-such-target' in set(targets) - makefile_targets()


def test_subcommands_are_read_from_usage():
    assert subcommands('usage: ptt bag [-h] ACTION ...\n\npositional arguments:\n  ACTION\n    from-kitti\n'
                       '              a KITTI folder\n    info      topics\n\noptions:\n') == {'from-kitti', 'info'}
    assert subcommands('usage: map_tile.py [-h] {build,error} ...\n\nA tile.\n') == {'build', 'error'}
    assert subcommands('usage: ptt register [-h] [--initial V [V ...] | --global]\n                    SOURCE TARGET\n'
                       ) is None
    assert subcommands('usage: ptt average [-h] --out OUT [--force] inputs [inputs ...]\n') is None


def test_slugs_follow_github():
    assert slug('Step status, confidence and recovery') == 'step-status-confidence-and-recovery'
    assert slug('register_node on real recordings') == 'register_node-on-real-recordings'
    assert slug('The node: register_node') == 'the-node-register_node'
    assert slug('`ptt register`') == 'ptt-register'
