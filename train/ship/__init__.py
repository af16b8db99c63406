"""The shipped models: which command makes each one, and ``masenv models``.

:mod:`train.ship.manifest` lists every directory of ``models/`` with the training
command that made it; :mod:`train.ship.install` copies a finished run into place
(atomically, with a generated ``PROVENANCE.md``); :mod:`train.ship.command` is the
console command (``masenv models list | check | remake``).
"""
