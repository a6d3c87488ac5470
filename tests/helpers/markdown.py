"""Reading one cell of a markdown table the report wrote (its header row starts with "| method |")."""


def cell(md: str, label: str, header: str) -> str:
    """The cell in the row labelled ``label`` and the column headed ``header``."""
    head = next(line for line in md.splitlines() if line.startswith("| method |"))
    headers = [c.strip() for c in head.strip("|").split("|")]
    row = next(line for line in md.splitlines() if line.startswith(f"| {label} |"))
    return [c.strip() for c in row.strip("|").split("|")][headers.index(header)]
