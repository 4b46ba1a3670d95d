"""tools part of nlk."""
