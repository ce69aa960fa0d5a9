"""Training and pseudo-label harvesting of the fusion network: scenes rendered or read from bags (uses io)."""
