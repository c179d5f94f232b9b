"""What the benches share: their --set SECTION.FIELD=VALUE settings, and one line instead of a traceback when the
user's input is wrong (bench/ is on sys.path when a bench runs as a script)."""
import json
import sys

from ptt_ros import RegistrarConfig
from ptt_ros.errors import UserError


def parse_settings(items):
    """--set SECTION.FIELD=VALUE items (VALUE as JSON, else text) -> {name: value}, checked: UserError in one line
    for a setting that does not exist or a value it cannot take."""
    out = {}
    for item in items:
        key, _, value = item.partition('=')
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
        if isinstance(out[key], list):
            out[key] = tuple(out[key])
    RegistrarConfig().with_values(out)
    return out


def run_bench(main):
    """Exits with main()'s return value; a UserError (a bad --set or path) ends in one line, no traceback."""
    try:
        sys.exit(main())
    except UserError as error:
        sys.exit(f'error: {error}')
