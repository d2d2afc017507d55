"""What a run is, wherever it runs (on a bus by the controller loop, or offline by ``hil
simulate``): its start state and the checks made before it, its time series and its result."""
