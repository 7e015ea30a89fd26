"""pytest's settings for the whole tree (the test fixtures and hooks are in tests/conftest.py).

``--doctest-modules`` imports every module under src/ to find its examples. `_torch` has none
and imports torch (2-2.5 s) at its import, so collecting it cost every xdist worker that much,
while one worker runs the torch tests (tests/test_autodiff.py guards that it stays without
examples).
"""

collect_ignore = ["src/kinchain/kinematics/_torch.py"]
