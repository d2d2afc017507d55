"""The controller service: the Zenoh endpoint, its commands and the run lifecycle around the loop."""
