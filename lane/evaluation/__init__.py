"""What ``python -m lane eval`` builds on: the benchmark's scoring rule (``scoring``), label
files of TuSimple and CULane (``labels``) and the image conditions (``conditions``)."""
