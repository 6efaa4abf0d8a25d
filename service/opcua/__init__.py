"""OPC UA gateway for plants whose SCADA speaks OPC UA (asyncua)."""
