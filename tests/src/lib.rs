//! Integration tests of momac live in `tests/`.
