# The exercise copies have their solution cells emptied: nbval runs only the full notebooks.
collect_ignore_glob = ["exercises/*", "make_exercises.py"]
