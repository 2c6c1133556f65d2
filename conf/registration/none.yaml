# No registration: a pre-aligned pair (same size, one pixel grid); the identity is used.
name: none
