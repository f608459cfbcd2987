"""aifjax: a pure-functional JAX core for active inference."""
