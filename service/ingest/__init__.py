"""What the worker lets in from the bus (issue #18): :mod:`service.ingest.admission`."""
