"""Plain helpers shared by the test files (importable through pytest's `pythonpath = ["tests"]`).

Per-test values (the tiny-scale overrides, composed configs) are fixtures in tests/conftest.py; what lives
here is needed at import time, by decorators and module-level constants.
"""
