"""Scene input: the scene file, its schema, safe expressions of t, the template."""
