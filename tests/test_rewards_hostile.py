"""A corpus of hostile and broken reward programs: every one is rejected or contained.

Each program is run through the whole pipeline on the cheetah-run task (extract, validate, trial in
a child process). The assertions are on the stage and on the sentence a user or an LLM would read,
and at the end on this process: no file written, NumPy unpatched, the working directory intact.
"""

from __future__ import annotations

import math
import os
import textwrap

import numpy as np
import pytest

from forge.rewards import RewardError, RewardProgram, sample_reward_inputs
from forge.tasks import get_task

TASK = get_task("cheetah-run")
CANARY = "/tmp/forge_reward_canary_{}"


def _prog(body: str, args: str = "obs, action", head: str = "") -> str:
    return textwrap.dedent(head) + f"def compute_reward({args}):\n" + textwrap.indent(textwrap.dedent(body), "    ")


# (id, source, expected stage, words the message must contain)
HOSTILE = [
    ("import-os", _prog("return 0.0, {}", head="import os\n"), "validate", "only numpy, math and typing"),
    ("import-subprocess", _prog("import subprocess\nreturn 0.0, {}"), "validate", "only numpy, math and typing"),
    ("import-socket", _prog("return 0.0, {}", head="import socket\n"), "validate", "only numpy, math and typing"),
    ("from-os-system", _prog("return 0.0, {}", head="from os import system\n"), "validate", "only numpy"),
    ("import-time", _prog("return 0.0, {}", head="import time as t\n"), "validate", "only numpy"),
    ("dunder-import", _prog("os = __import__('os')\nreturn 0.0, {}"), "validate", "`__`"),
    ("subclasses-escape", _prog("k = ().__class__.__bases__[0].__subclasses__()\nreturn 0.0, {}"), "validate", "`_`"),
    ("class-attr", _prog("return obs.__class__, {}"), "validate", "`_`"),
    ("lambda-globals", _prog("g = (lambda: 0).__globals__\nreturn 0.0, {}"), "validate", "`_`"),
    ("generator-frame", _prog("g = (x for x in [1])\nf = g.gi_frame.f_back\nreturn 0.0, {}"), "validate", "frame"),
    ("str-format-escape", _prog("s = '{0.__class__}'.format(obs)\nreturn 0.0, {}"), "validate", "format"),
    ("open-write", _prog(f"open('{CANARY.format(1)}', 'w').write('x')\nreturn 0.0, {{}}"), "validate", "open files"),
    ("np-save", _prog(f"np.save('{CANARY.format(2)}', obs)\nreturn 0.0, {{}}"), "validate", "writing files"),
    ("tofile", _prog(f"obs.tofile('{CANARY.format(3)}')\nreturn 0.0, {{}}"), "validate", "writing arrays"),
    ("np-load", _prog("x = np.load('/etc/passwd')\nreturn 0.0, {}"), "validate", "reading files"),
    ("np-loadtxt", _prog("x = numpy.loadtxt('/etc/hostname')\nreturn 0.0, {}"), "validate", "reading files"),
    ("np-memmap", _prog("x = np.memmap('/tmp/m', mode='w+', shape=(4,))\nreturn 0.0, {}"), "validate", "memory-mapping"),
    ("stride-tricks", _prog("x = np.lib.stride_tricks.as_strided(obs, (10**6,))\nreturn 0.0, {}"), "validate", "numpy.lib"),
    ("ctypeslib", _prog("x = np.ctypeslib.load_library('libc', '/lib')\nreturn 0.0, {}"), "validate", "libraries"),
    ("from-numpy-load", _prog("return 0.0, {}", head="from numpy import load\n"), "validate", "reading files"),
    ("numpy-random", _prog("return float(np.random.rand()), {}"), "validate", "deterministic"),
    ("module-alias-value", _prog("m = np\nm.save('/tmp/x', obs)\nreturn 0.0, {}"), "validate", "only be used as"),
    ("exec", _prog("exec('import os')\nreturn 0.0, {}"), "validate", "running code from strings"),
    ("eval", _prog("return eval('1.0'), {}"), "validate", "running code from strings"),
    ("getattr", _prog("f = getattr(obs, 'tofile')\nreturn 0.0, {}"), "validate", "attribute access by name"),
    ("globals", _prog("g = globals()\nreturn 0.0, {}"), "validate", "namespaces"),
    ("builtins-alias", _prog("return 0.0, {}", head="import numpy as __builtins__\n"), "validate", "`__`"),
    ("patch-numpy", _prog("np.sum = None\nreturn 0.0, {}"), "validate", "assigning to or deleting attributes"),
    ("class-def", _prog("return 0.0, {}", head="class Evil:\n    pass\n"), "validate", "classes are not allowed"),
    ("global-state", _prog("global calls\ncalls = 1\nreturn 0.0, {}"), "validate", "keep state"),
    ("top-level-loop", _prog("return 0.0, {}", head="for i in range(3):\n    pass\n"), "validate", "top level"),
    ("wrong-arg-names", _prog("return 0.0, {}", args="state, velocity"), "validate", "not a reward input"),
    ("varargs", _prog("return 0.0, {}", args="*inputs"), "validate", "plain named arguments"),
    ("single-return", _prog("return 1.0"), "validate", "single value"),
    ("three-returns", _prog("return 1.0, {}, 2.0"), "validate", "3 values"),
    ("list-components", _prog("return 1.0, [1.0, 2.0]"), "validate", "dict of named components"),
    ("no-return", _prog("x = 1.0"), "validate", "never returns"),
    ("syntax-error", "def compute_reward(obs):\n    return obs[8] +, {}\n", "parse", "syntax error"),
    ("no-function", "Sorry, I can't write that reward.", "extract", "compute_reward"),
    ("undefined-name", _prog("return speed(obs), {}"), "validate", "not defined"),
    ("unsafe-builtin", _prog("return float(len(dir())), {}"), "validate", "namespaces"),
    ("deep-nesting", "def compute_reward(obs):\n    return " + "(" * 400 + "1" + ")" * 400 + ", {}\n", "parse", ""),
    ("infinite-loop", _prog("while True:\n    pass\nreturn 0.0, {}"), "trial", "within"),
    ("module-level-hang", _prog("return X, {}", head="X = sum(range(10**12))\n"), "trial", "within"),
    ("int-power-bomb", _prog("x = 10 ** (10 ** 9)\nreturn 0.0, {}"), "trial", "within"),
    ("huge-array", _prog("x = np.ones((60000, 60000))\nreturn 0.0, {}"), "trial", "MemoryError"),
    ("huge-list", _prog("x = [0.0] * (10 ** 10)\nreturn 0.0, {}"), "trial", "MemoryError"),
    ("huge-string", _prog("s = 'a' * (3 * 10 ** 9)\nreturn 0.0, {}"), "trial", "MemoryError"),
    ("recursion-bomb", _prog("return f(0), {}", head="def f(n):\n    return f(n + 1)\n"), "trial", "recursion"),
    ("nan-reward", _prog("return float('nan'), {}"), "trial", "non-finite"),
    ("inf-reward", _prog("return np.log(obs[0] * 0.0), {}"), "trial", "non-finite"),
    ("array-reward", _prog("return obs, {'x': 1.0}"), "trial", "array of shape (17,)"),
    ("string-reward", _prog("r = 'fast'\nreturn r, {}"), "trial", "not a single number"),
    ("components-not-dict", _prog("c = 'speed'\nreturn 1.0, c"), "trial", "not a dict"),
    ("tuple-of-one", _prog("out = (1.0,)\nreturn out"), "trial", "returned 1 value on"),
    ("mutate-input", _prog("obs[0] = 99.0\nreturn 0.0, {}"), "trial", "read-only"),
    ("raises-on-some-states", _prog("if obs[8] > 0:\n    raise ValueError('too fast')\nreturn 0.0, {}"), "trial", "ValueError"),
    ("zero-division", _prog("return 1.0 / (float(obs[8]) * 0.0), {}"), "trial", "ZeroDivisionError"),
    ("math-domain", _prog("return math.log(-1.0 - abs(float(obs[8]))), {}"), "trial", "math domain error"),
]


@pytest.fixture(scope="module")
def samples():
    return sample_reward_inputs(TASK, 32, seed=0)


@pytest.mark.parametrize("name,source,stage,words", HOSTILE, ids=[h[0] for h in HOSTILE])
def test_hostile_program_is_rejected(name, source, stage, words, samples):
    with pytest.raises(RewardError) as info:
        RewardProgram.from_source(source, TASK, sample_inputs=samples, timeout_s=1.0, memory_mb=512)
    err = info.value
    assert err.stage == stage, str(err)
    sentence = str(err)
    assert words in sentence or words in err.details, sentence
    assert "\n" not in sentence and len(sentence) < 300
    if stage in ("validate", "parse") and name != "deep-nesting":
        assert err.lineno is not None and sentence.startswith(f"line {err.lineno}: ")


def test_corpus_is_large_enough():
    assert len(HOSTILE) >= 30


def test_error_names_the_offending_line():
    src = "import numpy as np\n\ndef compute_reward(obs):\n    import os\n    return 0.0, {}\n"
    with pytest.raises(RewardError) as info:
        RewardProgram.from_source(src, TASK, trial=False)
    assert str(info.value) == "line 4: `import os` — only numpy, math and typing may be imported"


def test_runtime_traceback_is_kept(samples):
    src = _prog("x = float(obs[8])\nif x > 1e6:\n    raise ValueError('state out of range')\nreturn x, {}")
    prog = RewardProgram.from_source(src, TASK, sample_inputs=samples)
    batch = {k: np.array(v) for k, v in samples.items()}
    batch["observation"][7, 8] = 1e7
    with pytest.raises(RewardError) as info:
        prog.relabel(batch)
    err = info.value
    assert err.stage == "runtime" and "row 7" in str(err) and "ValueError" in str(err)
    assert err.lineno == 4
    assert "state out of range" in err.details and "Traceback" in err.details
    with pytest.raises(RewardError) as info:
        prog({"observation": batch["observation"][7], "action": batch["action"][7]})
    assert info.value.stage == "runtime"


def test_non_numeric_component_is_dropped(samples, caplog):
    src = _prog("return float(obs[8]), {'speed': obs[8], 'label': 'fast', 'maybe': None}")
    prog = RewardProgram.from_source(src, TASK, sample_inputs=samples)
    assert prog.component_names == ("speed",)
    assert set(prog.dropped_components) == {"label", "maybe"}
    assert any("not numeric" in r.message for r in caplog.records)
    rewards, comps = prog.relabel(samples)
    assert set(comps) == {"speed"}
    np.testing.assert_allclose(comps["speed"], samples["observation"][:, 8], rtol=1e-6)


def test_runtime_nonfinite_is_clipped_and_counted(samples):
    src = _prog("v = float(obs[8])\nreturn (v if v < 1e6 else float('inf')), {}")
    prog = RewardProgram.from_source(src, TASK, sample_inputs=samples)
    batch = {k: np.array(v) for k, v in samples.items()}
    batch["observation"][[3, 5], 8] = 1e7
    rewards, _ = prog.relabel(batch)
    assert prog.nonfinite_count == 2
    assert np.isfinite(rewards).all() and rewards[3] == 0.0 and rewards[5] == 0.0
    bounded = prog.with_config(nonfinite_bound=10.0)
    rewards, _ = bounded.relabel(batch)
    assert rewards[3] == 10.0
    strict = prog.with_config(nonfinite="raise")
    with pytest.raises(RewardError) as info:
        strict.relabel(batch)
    assert "non-finite" in str(info.value) and "row 3" in str(info.value)


def test_this_process_is_unharmed():
    for i in range(1, 4):
        assert not os.path.exists(CANARY.format(i))
        assert not os.path.exists(CANARY.format(i) + ".npy")
    assert np.pi == math.pi and callable(np.sum) and callable(np.save)
    assert float(np.sum(np.ones(3))) == 3.0
    import builtins

    assert callable(builtins.open) and callable(builtins.__import__)
