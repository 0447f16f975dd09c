"""Navigation policies: the Policy protocol, NaVILA action vocabulary, surrogate VLA."""
