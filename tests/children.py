"""Child processes and deadlines for the tests that need them.

* **SIGINT in the child.** A shell that starts the suite in the background (``pytest
  &``, CI runners, ``nohup``) starts it with SIGINT *ignored*, children inherit
  that, and Python then installs no ``KeyboardInterrupt`` handler: a test that
  interrupts a child with SIGINT would wait for nothing. :data:`SIGINT_PRELUDE`
  (first statement of the child's code) and :func:`python_module` restore
  Python's own SIGINT handler in the child, whatever the parent inherited.
* **Deadlines.** :func:`scaled` stretches a generous base deadline by the machine's
  load and by ``MASENV_TEST_TIME_SCALE`` (a factor >= 1 for very slow machines),
  so waiting tests do not fail on a busy machine while a hung child still fails.
"""

from __future__ import annotations

import os
import sys

__all__ = ["SIGINT_PRELUDE", "TIME_SCALE_ENV", "python_module", "scaled"]

#: Python statement restoring the default KeyboardInterrupt handler of SIGINT.
SIGINT_PRELUDE = (
    "import signal; signal.signal(signal.SIGINT, signal.default_int_handler)"
)
#: Environment variable with an extra deadline factor (>= 1; default 1).
TIME_SCALE_ENV = "MASENV_TEST_TIME_SCALE"


def python_module(module: str, *args: str) -> list[str]:
    """``python -m module args`` with SIGINT raising KeyboardInterrupt in the child."""
    code = (
        f"{SIGINT_PRELUDE}; import runpy; "
        f"runpy.run_module({module!r}, run_name='__main__', alter_sys=True)"
    )
    return [sys.executable, "-c", code, *args]


def scaled(seconds: float) -> float:
    """``seconds`` (a generous deadline on an idle machine) stretched for load.

    The factor is ``max(1, load average / CPUs)`` times ``MASENV_TEST_TIME_SCALE``.
    """
    extra = float(os.environ.get(TIME_SCALE_ENV, "1") or "1")
    try:
        load = os.getloadavg()[0] / (os.cpu_count() or 1)
    except OSError:  # no load average on this platform
        load = 1.0
    return seconds * max(1.0, load) * max(1.0, extra)
