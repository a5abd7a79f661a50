"""The bag-positioning application built on the library."""
