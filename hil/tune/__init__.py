"""``hil tune``: a genetic algorithm over a controller file's numbers (paper 001 Sec. 5.2).

A *space* (:mod:`hil.tune.space`) names dotted keys of a controller file with bounds; a candidate
is the controller file's document with those keys overridden. Its *objectives*
(:mod:`hil.tune.objectives`) are figures of a closed-loop simulation under the robot file's
plant (friction on), evaluated a population at a time (:mod:`hil.tune.evaluate`) in this
process, in local worker processes or on a Dask cluster (:mod:`hil.tune.executors`). The search
itself is pymoo's GA or NSGA-II driven by ask-and-tell (:mod:`hil.tune.search`), checkpointed
after every generation; :mod:`hil.tune.output` writes the tuned controller file and the figures.
"""
