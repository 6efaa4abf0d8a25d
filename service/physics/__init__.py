"""First-principle rotor-bearing model: FE rotor, bearings, malfunctions, transients."""
