"""The own-ship plant: one model definition (:mod:`fmus.model`) rendered into an FMI
Co-Simulation FMU (:mod:`fmus.generate`, :mod:`fmus.build`) and a Python oracle
(:mod:`fmus.oracle`)."""
