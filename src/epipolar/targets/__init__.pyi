from . import board as board
from .board import (
    Board as Board,
    BoardKind as BoardKind,
    load_board_file as load_board_file,
    parse_board as parse_board,
)
from . import printing as printing
from .printing import (
    layout_sheet as layout_sheet,
    M_PER_INCH as M_PER_INCH,
    MAX_DPI as MAX_DPI,
    MIN_DPI as MIN_DPI,
    MIN_QUIET_ZONE_FRACTION as MIN_QUIET_ZONE_FRACTION,
    Paper as Paper,
    PT_PER_M as PT_PER_M,
    save_board_sheet as save_board_sheet,
    SheetLayout as SheetLayout,
    SUPPORTED_SUFFIXES as SUPPORTED_SUFFIXES,
)
