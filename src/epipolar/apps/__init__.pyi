from . import capture_web as capture_web
from .capture_web import (
    CaptureServer as CaptureServer,
    check_port as check_port,
    PAGE as PAGE,
)
from . import run_options as run_options
from .run_options import (
    parse_period as parse_period,
    parse_rows as parse_rows,
)
from . import runmode as runmode
from .runmode import (
    CycleResult as CycleResult,
    EXIT_INTERRUPTED as EXIT_INTERRUPTED,
    EXIT_SOURCE_FAILED as EXIT_SOURCE_FAILED,
    HealthMonitorLike as HealthMonitorLike,
    RunMode as RunMode,
    RunOptions as RunOptions,
    RunSummary as RunSummary,
    time_cycles as time_cycles,
)
from . import show as show
from .show import (
    render_show as render_show,
    ShowKind as ShowKind,
)
from . import triggers as triggers
from .triggers import (
    continuous_trigger as continuous_trigger,
    lines_trigger as lines_trigger,
    period_trigger as period_trigger,
)
