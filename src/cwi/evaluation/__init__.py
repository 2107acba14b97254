"""Evaluation of trained policies: the fixed protocol (`protocol`) and its metrics (`metrics`)."""
