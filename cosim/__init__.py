"""The generic co-simulation engine: the slave protocol, FMU slaves (FMI 1.0, 2.0, 3.0), the
checked system builder, and the fixed-step execution with its algorithms and observers.  It
imports no other package of this project and needs only numpy, pandas and FMPy."""
