def chosen_width(default: int) -> int:
    return default
