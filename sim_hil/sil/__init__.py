"""The process-level SIL: the world in real time behind emulated devices on pseudo-terminals, a real
`follow-onboard run` process per robot and one `follow-fleet run`, on zenoh over 127.0.0.1."""
