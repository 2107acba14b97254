"""The comparison's baselines (paper Sec. IV-B), re-implemented on CWI's task and learner: each
module gives `cwi.variants` its method's env and learner changes; `symmetry` holds the left/right
mirror maps that HOMIE* uses (and other baselines may)."""
