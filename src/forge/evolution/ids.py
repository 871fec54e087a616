"""Individual ids: ``gGG-cCC``, the generation and the child's slot in it (sortable, readable in a listing)."""

from __future__ import annotations


def individual_id(generation: int, index: int) -> str:
    return f"g{generation:02d}-c{index:02d}"


def parse_id(ident: str) -> tuple[int, int]:
    g, c = ident.split("-")
    return int(g[1:]), int(c[1:])
