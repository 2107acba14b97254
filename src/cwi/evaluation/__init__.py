"""Evaluation of trained policies: the metrics (`metrics`), the fixed protocol (`protocol`,
`cwi eval`), the studies' outputs (`compare`, `cwi compare`) and the studies themselves
(`experiment`, `cwi experiment`)."""
