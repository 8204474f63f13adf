"""`make fuzz`: random trials against the built FMUs through fmpy's FMU2Slave.

The supervisor (`supervisor.py`, run by `python -m fuzz`) deals the trials to at most two
worker processes (`worker.py`) and gives each trial a watchdog; a worker that dies or overruns
is recorded with the trial's FMU, kind and seed (so `--replay` runs it again) and replaced by a
fresh one. A trial (`trials.py`) drives one FMU through fmpy (`host.py`), the way a user of
fmpy would, plus its raw ctypes functions for the misuse fmpy's wrapper cannot express, and
judges every call (`verdict.py`). What each FMU is (its variables, parameter bounds, nominal
inputs) comes from `catalogue.py`, which only the supervisor imports: the workers never import
the project's `fmus` package, so the FMUs run the code they carry.
"""
