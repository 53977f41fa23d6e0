"""Co-simulation master: slaves, connections, the fixed-step algorithm, recording, scenarios
and the command line."""
