"""The FastAPI app for SCADA and people."""
