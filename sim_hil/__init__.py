"""Software in the loop: the simulated world, emulated devices, the fast fleet, scenarios and metrics."""
