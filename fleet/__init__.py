"""The fleet coordinator: target fusion, target-centred map, potential field, formation, assignment."""
