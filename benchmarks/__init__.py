"""Benchmarks of the simulator and the estimators, kept out of the library packages.

:mod:`benchmarks.harness` holds what every benchmark shares: the timer, the record of the machine it ran
on and the writer of its JSON, Markdown and figures. The benchmarks themselves, each driven by a script
``scripts/bench_*.py``:

======================== ===================================== ==========================================
module                   script                                report (in ``docs/benchmarks``)
======================== ===================================== ==========================================
:mod:`.spot`             ``scripts/bench_spot_accuracy.py``    ``spot-accuracy-vs-time.{json,md,png}``
:mod:`.exr_io`           ``scripts/bench_exr.py``              ``exr-io.{json,md}``
:mod:`.render`           ``scripts/bench_render.py``           ``render-speed.{json,md}``
:mod:`.classic`          ``scripts/bench_classic.py``          ``classic-estimators.{json,md}``
:mod:`.onnx_throughput`  ``scripts/bench_onnx.py``             ``onnx-throughput.{json,md}``
======================== ===================================== ==========================================

Each module is imported on its own (``from benchmarks import render`` loads Mitsuba, ``onnx_throughput``
PyTorch and onnxruntime); this package imports none of them.
"""
