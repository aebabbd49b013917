"""Emulated hardware for the SIL, byte for byte over pseudo-terminals: RPLIDAR, LD06/LD19, an ODrive pair
behind an
slcan adapter. Each runs in its own thread (start/stop, or a context manager) and is driven by callables,
so it
never imports the simulated world; fault injection on each."""
