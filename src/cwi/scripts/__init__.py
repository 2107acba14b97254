"""The scripts behind `cwi train` and `cwi play`, as mjlab's `scripts/` (train.py, play.py): each
puts a task (`cwi.tasks`), a method (`cwi.variants`), the env and the learner together, so they
sit at the face level, above all of those. Light to import: `cwi` builds its parser from their
option types without torch or mjlab."""
