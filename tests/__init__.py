"""PoleWatch test suite (a package, so test modules are imported as ``tests.<area>.<module>``)."""
