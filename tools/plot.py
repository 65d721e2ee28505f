#!/usr/bin/python3
"""Figures from an xtfc driver's output directory (the paper's Section III figures).

Usage:
    python3 tools/plot.py DIR [--out OUTDIR]

DIR is a driver's --output_dir. The PNGs go into OUTDIR (created if needed; DIR by default),
one line is printed per file written, and a figure whose inputs are absent is skipped with a
"skipped <name>: <why>" line. Bad input (DIR missing, no summary.json, a malformed CSV, an
unwritable OUTDIR) prints one "error: ..." line on stderr and exits with code 1.

Inputs: summary.json (required), loss_history.csv, value_grid.csv, trajectories.csv.
Needs numpy and matplotlib: Debian's python3-numpy/python3-matplotlib (tools/setup.sh) belong
to /usr/bin/python3, so run it with that interpreter if python3 on PATH is a pyenv or venv one.

Figures:
    value.png        n = 2: filled contour of the learned V over the validation grid.
    value_error.png  n = 2, exact V* known: |V - V*| on a log colour scale.
    residual.png     |HJB residual|: log-scale contour for n = 2, histogram of log10 for n != 2.
    loss.png         Ceres cost and gradient norm per iteration, log y axis.
    trajectories.png states and controls vs t of trajectory id 0, one line style per policy.
    phase.png        n = 2: V contour lines with every xtfc Monte Carlo trajectory in (x1, x2).
    monte_carlo.png  n >= 3: every xtfc trajectory, one panel per state and per control (<= 3).
"""

import argparse
import csv
import json
import math
import os
import sys
import tempfile

try:
    import matplotlib

    matplotlib.use("Agg")  # no display on build machines; must precede any pyplot/figure use
    import numpy as np
    from matplotlib import colors, ticker, tri
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
except ImportError as missing:
    # Debian's python3-matplotlib lives in /usr/bin/python3's site-packages, not in a pyenv/venv.
    sys.stderr.write(f"error: {missing.name or missing} is not importable by {sys.executable}; "
                     "install python3-matplotlib and python3-numpy (tools/setup.sh) or run "
                     "with /usr/bin/python3\n")
    sys.exit(1)

FIGSIZE = (6.0, 4.5)
DPI = 120
TIME_LABEL = "t [s]"
# The driver writes the learned controller's trajectories as "xtfc"; comparisons are dashed so
# that where they coincide with the learned one the solid line still shows through.
POLICY_STYLES = {"xtfc": "-", "lqr": "--", "exact": "-."}
OTHER_POLICY_STYLE = ":"


class InputError(Exception):
    """Bad input: reported as one 'error:' line and exit code 1."""


class Skip(Exception):
    """A figure whose inputs are absent; the message says why."""


# ----------------------------------------------------------------------------------------------
# Reading the inputs. Everything is read and checked before any figure is drawn, so a malformed
# file never leaves half of the figures rewritten.


def load_summary(directory):
    path = os.path.join(directory, "summary.json")
    if not os.path.isfile(path):
        raise InputError(f"{path}: not found (is {directory} a driver's --output_dir?)")
    try:
        with open(path, encoding="utf-8") as f:
            summary = json.load(f)
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read: {e}") from None
    except json.JSONDecodeError as e:
        raise InputError(f"{path}: not valid JSON: {e}") from None
    if not isinstance(summary, dict):
        raise InputError(f"{path}: expected a JSON object")
    if not isinstance(summary.get("problem"), str):
        raise InputError(f"{path}: 'problem' must be a string")
    for key, minimum in (("num_states", 1), ("num_controls", 0)):
        value = summary.get(key)
        # bool is an int in Python; true/false is not a dimension.
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise InputError(f"{path}: '{key}' must be an integer >= {minimum}")
    return summary


def read_table(path, header, text_columns=(), optional_columns=(), header_hint="",
               older_headers=()):
    """Columns of a CSV with exactly this header, or None when the file does not exist.

    Numeric columns become float arrays with NaN for empty fields (the driver writes non-finite
    values as empty fields); only optional_columns may have them. text_columns stay strings.
    A file with one of older_headers (what earlier versions of the drivers wrote) is read with
    that header, so old output directories still plot.
    """
    if not os.path.exists(path):
        return None
    try:
        with open(path, newline="", encoding="utf-8") as f:
            records = list(csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise InputError(f"{path}: cannot read: {e}") from None
    if not records:
        raise InputError(f"{path}: empty file, expected the header '{','.join(header)}'")
    found = [name.strip() for name in records[0]]
    if found != header and found in [list(h) for h in older_headers]:
        header = found
    if found != header:
        raise InputError(f"{path}: header is '{','.join(records[0])}', "
                         f"expected '{','.join(header)}'{header_hint}")
    values = {name: [] for name in header}
    for line, record in enumerate(records[1:], start=2):
        if not record:
            continue  # a trailing blank line is not a row
        if len(record) != len(header):
            raise InputError(f"{path} line {line}: {len(record)} fields, "
                             f"the header has {len(header)}")
        for name, field in zip(header, record):
            values[name].append(parse_field(path, line, name, field.strip(), text_columns,
                                            optional_columns))
    return {name: (np.array(column, dtype=object) if name in text_columns
                   else np.array(column, dtype=float))
            for name, column in values.items()}


def parse_field(path, line, name, field, text_columns, optional_columns):
    if name in text_columns:
        if not field:
            raise InputError(f"{path} line {line}: '{name}' is empty")
        return field
    if not field:
        if name in optional_columns:
            return math.nan
        raise InputError(f"{path} line {line}: '{name}' is empty")
    try:
        return float(field)
    except ValueError:
        raise InputError(f"{path} line {line}: '{name}' is '{field}', not a number") from None


def state_names(n):
    return [f"x{i + 1}" for i in range(n)]


def control_names(m):
    return [f"u{k + 1}" for k in range(m)]


def load_inputs(directory, summary):
    n, m = summary["num_states"], summary["num_controls"]
    inputs = {"summary": summary, "n": n, "m": m}
    # The state and control columns are checked against summary.json; say so when they differ.
    hint = f" (summary.json has num_states = {n}, num_controls = {m})"
    inputs["loss"] = read_table(os.path.join(directory, "loss_history.csv"),
                                ["iteration", "cost", "gradient_norm", "seconds",
                                 "iteration_seconds", "linear_solver_iterations"],
                                older_headers=[["iteration", "cost", "gradient_norm", "seconds"]])
    # A non-finite learned value or residual is written as an empty field, so every derived
    # column may be empty, not only V_exact/abs_error.
    inputs["grid"] = read_table(os.path.join(directory, "value_grid.csv"),
                                state_names(n) + ["V", "V_exact", "abs_error", "residual"],
                                optional_columns=("V", "V_exact", "abs_error", "residual"),
                                header_hint=hint)
    path = os.path.join(directory, "trajectories.csv")
    table = read_table(path, ["id", "t"] + state_names(n) + control_names(m) +
                       ["cost", "policy"], text_columns=("policy",), header_hint=hint)
    inputs["trajectories"] = None if table is None else split_trajectories(path, table)
    return inputs


def split_trajectories(path, table):
    """{policy: {id: {column: array}}}, each trajectory ordered by t."""
    ids = table["id"]
    if not np.all(np.isfinite(ids) & (ids == np.round(ids))):
        raise InputError(f"{path}: 'id' must be an integer in every row")
    if not np.all(np.isfinite(table["t"])):
        raise InputError(f"{path}: 't' must be finite in every row")
    result = {}
    for policy in dict.fromkeys(table["policy"]):  # first-seen order keeps the legend stable
        of_policy = table["policy"] == policy
        result[policy] = {}
        for trajectory_id in np.unique(ids[of_policy]).astype(int):
            rows = np.flatnonzero(of_policy & (ids == trajectory_id))
            rows = rows[np.argsort(table["t"][rows], kind="stable")]
            result[policy][trajectory_id] = {name: column[rows] for name, column in table.items()}
    return result


# ----------------------------------------------------------------------------------------------
# Helpers shared by the figures.


def new_figure(nrows=1, ncols=1, size=FIGSIZE, **kwargs):
    # Figure() without pyplot: no global figure registry to leak into or to close.
    fig = Figure(figsize=size, dpi=DPI)
    return fig, fig.subplots(nrows, ncols, **kwargs)


def tex_escape(text):
    # Titles go through mathtext; a user's problem name with '$' must not start math mode.
    return text.replace("$", r"\$")


def math_name(name):
    """'x12' -> '$x_{12}$', the state and control names as the paper typesets them."""
    return f"${name[0]}_{{{name[1:]}}}$"


def title_prefix(inputs):
    return tex_escape(inputs["summary"]["problem"])


def require_grid(inputs, figure_needs_2d=True):
    if figure_needs_2d and inputs["n"] != 2:
        raise Skip(f"needs n = 2 states, the problem has {inputs['n']}")
    grid = inputs["grid"]
    if grid is None:
        raise Skip("no value_grid.csv")
    if len(grid["x1"]) == 0:
        raise Skip("value_grid.csv has no rows")
    return grid


def require_column(grid, name, why):
    values = grid[name]
    if not np.any(np.isfinite(values)):
        raise Skip(why)
    return values


def positive_for_log(values):
    """|values| with zeros raised to the smallest positive one, so that a log scale shows them."""
    magnitude = np.abs(values)
    positive = magnitude[np.isfinite(magnitude) & (magnitude > 0)]
    if positive.size == 0:
        return None
    return np.where(magnitude == 0, positive.min(), magnitude)


def log_levels(values, count=25):
    finite = values[np.isfinite(values)]
    low, high = finite.min(), finite.max()
    if high <= low * 1.0001:
        # A constant field still needs a band of levels to draw anything.
        low, high = low / 2, high * 2
    return np.geomspace(low, high, count)


def regular_grid(x1, x2):
    """(nx1, nx2) when the points form the driver's tensor grid with x1 fastest, else None."""
    u1, u2 = np.unique(x1), np.unique(x2)
    if len(u1) < 2 or len(u2) < 2 or len(u1) * len(u2) != len(x1):
        return None
    shape = (len(u2), len(u1))
    if np.all(x1.reshape(shape) == u1[None, :]) and np.all(x2.reshape(shape) == u2[:, None]):
        return len(u1), len(u2)
    return None


def plane_contour(ax, grid, values, filled, **kwargs):
    """Contour of one value_grid column in the (x1, x2) plane.

    The driver's grid is drawn as a grid; anything else (a user's own sampling) is triangulated
    rather than rejected.
    """
    x1, x2 = grid["x1"], grid["x2"]
    shape = regular_grid(x1, x2)
    if shape is not None:
        nx1, nx2 = shape
        z = np.ma.masked_invalid(values.reshape(nx2, nx1))
        draw = ax.contourf if filled else ax.contour
        return draw(x1.reshape(nx2, nx1), x2.reshape(nx2, nx1), z, **kwargs)
    keep = np.isfinite(values)
    if np.count_nonzero(keep) < 3:
        raise Skip("fewer than 3 finite points to contour")
    draw = ax.tricontourf if filled else ax.tricontour
    try:
        return draw(tri.Triangulation(x1[keep], x2[keep]), values[keep], **kwargs)
    except (ValueError, RuntimeError) as e:  # collinear or duplicate points
        raise Skip(f"cannot triangulate the points: {e}") from None


def label_plane(ax):
    ax.set_xlabel(math_name("x1"))
    ax.set_ylabel(math_name("x2"))
    ax.set_aspect("auto")


def log_contour_figure(grid, magnitude, title, colorbar_label):
    fig, ax = new_figure()
    levels = log_levels(magnitude)
    contours = plane_contour(ax, grid, magnitude, filled=True, levels=levels,
                             norm=colors.LogNorm(vmin=levels[0], vmax=levels[-1]),
                             cmap="magma")
    # By default a contour colour bar labels some of the (arbitrary) levels; decades and their
    # 2 and 5 multiples read better, and still give ticks when the range is under a decade.
    bar = fig.colorbar(contours, ax=ax, label=colorbar_label,
                       ticks=ticker.LogLocator(subs=(1.0, 2.0, 5.0)),
                       format=ticker.LogFormatterSciNotation(labelOnlyBase=False))
    bar.ax.minorticks_off()
    label_plane(ax)
    ax.set_title(title)
    return fig


# ----------------------------------------------------------------------------------------------
# The figures. Each returns a Figure or raises Skip.


def figure_value(inputs):
    grid = require_grid(inputs)
    values = require_column(grid, "V", "V is empty (non-finite) at every point")
    fig, ax = new_figure()
    contours = plane_contour(ax, grid, values, filled=True, levels=20, cmap="viridis")
    fig.colorbar(contours, ax=ax, label="$V$")
    label_plane(ax)
    ax.set_title(f"{title_prefix(inputs)}: learned value function $V(x)$")
    return fig


def figure_value_error(inputs):
    grid = require_grid(inputs)
    errors = require_column(grid, "abs_error", "no exact value function (abs_error is empty)")
    magnitude = positive_for_log(errors)
    if magnitude is None:
        raise Skip("|V - V*| is zero at every point, nothing to show on a log scale")
    # The maximum of the plotted column, i.e. over exactly the points shown.
    title = (f"{title_prefix(inputs)}: $|V - V^*|$, max {np.nanmax(np.abs(errors)):.3g}")
    return log_contour_figure(grid, magnitude, title, "$|V - V^*|$")


def figure_residual(inputs):
    grid = require_grid(inputs, figure_needs_2d=False)
    residual = require_column(grid, "residual", "the residual is empty at every point")
    magnitude = positive_for_log(residual)
    if magnitude is None:
        raise Skip("the HJB residual is zero at every point, nothing to show on a log scale")
    title = (f"{title_prefix(inputs)}: HJB residual, "
             f"max {np.nanmax(np.abs(residual)):.3g}")
    if inputs["n"] == 2:
        return log_contour_figure(grid, magnitude, title, "|HJB residual|")
    return residual_histogram(magnitude, np.count_nonzero(residual == 0), title)


def residual_histogram(magnitude, zeros, title):
    # Off the plane (n >= 3 scattered points, or a 1-D line) a map is impossible or says little;
    # the distribution of the residual's magnitude is what a reader compares between runs.
    fig, ax = new_figure()
    logs = np.log10(magnitude[np.isfinite(magnitude)])
    ax.hist(logs, bins=60, color="tab:blue", edgecolor="white", linewidth=0.3)
    ax.set_xlabel(r"$\log_{10}$ |HJB residual|" +
                  (f"  ({zeros} exact zeros shown at the minimum)" if zeros else ""))
    ax.set_ylabel(f"points (of {len(logs)})")
    ax.set_title(title)
    return fig


def figure_loss(inputs):
    loss = inputs["loss"]
    if loss is None:
        raise Skip("no loss_history.csv")
    iterations = loss["iteration"]
    if len(iterations) == 0:
        raise Skip("loss_history.csv has no rows")
    fig, ax = new_figure()
    # Markers when sparse: a single row (no refinement iterations) would otherwise be invisible.
    marker = "o" if len(iterations) <= 60 else None
    drawn = False
    for name, label, color in (("cost", "cost", "tab:blue"),
                               ("gradient_norm", "gradient norm", "tab:orange")):
        # A log axis cannot show 0 (a cost that converged exactly); leave those points out.
        values = np.where(loss[name] > 0, loss[name], np.nan)
        if np.any(np.isfinite(values)):
            ax.plot(iterations, values, marker=marker, markersize=3, color=color, label=label)
            drawn = True
    if not drawn:
        raise Skip("cost and gradient norm are zero at every iteration")
    ax.set_yscale("log")
    if len(iterations) == 1:
        # An axis one point wide would be labelled in fractions of an iteration.
        ax.set_xlim(iterations[0] - 1, iterations[0] + 1)
        ax.set_xticks(iterations)
    else:
        ax.xaxis.set_major_locator(ticker.MaxNLocator(integer=True))
    ax.set_xlabel("Ceres iteration")
    ax.set_title(f"{title_prefix(inputs)}: loss history")
    ax.grid(True, which="major", alpha=0.3)
    ax.legend()
    return fig


def require_trajectories(inputs):
    trajectories = inputs["trajectories"]
    if trajectories is None:
        raise Skip("no trajectories.csv")
    if not trajectories:
        raise Skip("trajectories.csv has no rows")
    return trajectories


def policy_style(policy):
    return POLICY_STYLES.get(policy, OTHER_POLICY_STYLE)


def ordered_policies(trajectories):
    # The learned policy first, so the dashed comparisons are drawn over it.
    return sorted(trajectories, key=lambda policy: policy != "xtfc")


def figure_trajectories(inputs):
    trajectories = require_trajectories(inputs)
    first = {policy: runs[0] for policy, runs in trajectories.items() if 0 in runs}
    if not first:
        raise Skip("no trajectory with id 0")
    groups = [("state", state_names(inputs["n"]))]
    if inputs["m"] > 0:
        groups.append(("control", control_names(inputs["m"])))
    fig, axes = new_figure(len(groups), 1, size=(7.0, 5.5), sharex=True, squeeze=False)
    for row, (ax, (kind, names)) in enumerate(zip(axes[:, 0], groups)):
        # The policies' line styles hold for both panels, so they are listed once, on top.
        draw_components(ax, first, names, list_policies=row == 0)
        ax.set_ylabel(kind)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel(TIME_LABEL)
    # Every policy starts id 0 from the same --x0; take it from whichever run comes first.
    run = next(iter(first.values()))
    start = ", ".join(f"{run[name][0]:.3g}" for name in state_names(inputs["n"]))
    axes[0, 0].set_title(f"{title_prefix(inputs)}: closed loop from $x_0$ = ({start})")
    return fig


def draw_components(ax, runs, names, list_policies):
    """One colour per component, one line style per policy, legend of both."""
    palette = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    for policy in ordered_policies(runs):
        run = runs[policy]
        for index, name in enumerate(names):
            ax.plot(run["t"], run[name], linestyle=policy_style(policy),
                    color=palette[index % len(palette)], linewidth=1.4)
    handles = [Line2D([], [], color=palette[i % len(palette)], label=math_name(name))
               for i, name in enumerate(names)]
    if list_policies:
        handles += [Line2D([], [], color="0.2", linestyle=policy_style(policy),
                           label=f"{policy}, cost {runs[policy]['cost'][-1]:.4g}")
                    for policy in ordered_policies(runs)]
    # Outside the axes: trajectories start anywhere, so no corner is reliably empty.
    ax.legend(handles=handles, fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))


def learned_runs(trajectories):
    runs = trajectories.get("xtfc")
    if not runs:
        raise Skip("no trajectories of policy xtfc")
    return runs


def figure_phase(inputs):
    if inputs["n"] != 2:
        raise Skip(f"needs n = 2 states, the problem has {inputs['n']}")
    runs = learned_runs(require_trajectories(inputs))
    fig, ax = new_figure()
    on_contours = value_contour_lines(fig, ax, inputs["grid"])
    for trajectory_id, run in runs.items():
        ax.plot(run["x1"], run["x2"], color="tab:red", linewidth=0.9, alpha=0.8)
        ax.plot(run["x1"][0], run["x2"][0], "o", color="tab:red", markersize=4,
                markeredgecolor="black", markeredgewidth=0.5)
    ax.plot(0, 0, "k+", markersize=10)
    label_plane(ax)
    where = " on $V$ contours" if on_contours else ""
    ax.set_title(f"{title_prefix(inputs)}: {len(runs)} xtfc trajectories{where}")
    return fig


def value_contour_lines(fig, ax, grid):
    """Thin V contours under the trajectories; False when there is no V to draw."""
    # The trajectories are the point of the figure; without a grid they are drawn alone.
    if grid is None or len(grid["x1"]) == 0 or not np.any(np.isfinite(grid["V"])):
        return False
    values = grid["V"]
    low, high = np.nanmin(values), np.nanmax(values)
    if high <= low:
        return False
    # V is near-quadratic around its minimum, so square-spaced levels look evenly spaced.
    levels = low + (high - low) * np.linspace(0, 1, 16)[1:] ** 2
    lines = plane_contour(ax, grid, values, filled=False, levels=levels, cmap="viridis",
                          linewidths=0.7)
    # Round ticks rather than the (square-spaced, hence odd) level values.
    fig.colorbar(lines, ax=ax, label="$V$", ticks=ticker.MaxNLocator(6),
                 spacing="proportional")
    return True


def figure_monte_carlo(inputs):
    n, m = inputs["n"], inputs["m"]
    if n < 3:
        raise Skip(f"needs n >= 3 states, the problem has {n}" +
                   (" (phase.png is its n = 2 counterpart)" if n == 2 else ""))
    runs = learned_runs(require_trajectories(inputs))
    shown_controls = control_names(min(m, 3))
    # Three columns as in the paper; more than three states continue on further rows.
    state_rows = math.ceil(n / 3)
    rows = state_rows + (1 if shown_controls else 0)
    fig, axes = new_figure(rows, 3, size=(10.0, 2.6 * rows + 0.4), sharex=True, squeeze=False)
    panels = [(axes[i // 3, i % 3], name) for i, name in enumerate(state_names(n))]
    panels += [(axes[state_rows, k], name) for k, name in enumerate(shown_controls)]
    for ax, name in panels:
        for run in runs.values():
            ax.plot(run["t"], run[name], color="tab:blue", linewidth=0.7, alpha=0.4)
        ax.set_ylabel(math_name(name))
        ax.grid(True, alpha=0.3)
    used = {id(ax) for ax, _ in panels}
    label_time_axes(axes, used)
    note = f" (u1..u3 of {m} shown)" if m > 3 else ""
    fig.suptitle(f"{title_prefix(inputs)}: {len(runs)} xtfc Monte Carlo trajectories{note}")
    return fig


def label_time_axes(axes, used):
    """Spare panels off; the lowest panel of each column gets the time ticks and label."""
    for ax in axes.flat:
        if id(ax) not in used:
            ax.set_axis_off()
    for column in axes.T:
        shown = [ax for ax in column if id(ax) in used]
        if shown:
            # sharex hid the tick labels of every row but the last, which may be switched off.
            shown[-1].tick_params(labelbottom=True)
            shown[-1].set_xlabel(TIME_LABEL)


FIGURES = [
    ("value.png", figure_value),
    ("value_error.png", figure_value_error),
    ("residual.png", figure_residual),
    ("loss.png", figure_loss),
    ("trajectories.png", figure_trajectories),
    ("phase.png", figure_phase),
    ("monte_carlo.png", figure_monte_carlo),
]


# ----------------------------------------------------------------------------------------------
# Output.


def save_atomically(fig, path):
    """A reader never sees a half-written PNG: write beside the target, then rename over it."""
    fig.tight_layout()
    directory, name = os.path.split(path)
    handle, temporary = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(handle, "wb") as f:
            fig.savefig(f, format="png", dpi=DPI)
        # mkstemp's 0600 would hide the figure from other users; give what open() would.
        os.chmod(temporary, 0o666 & ~current_umask())
        os.replace(temporary, path)
    except BaseException:
        try:
            os.unlink(temporary)
        except FileNotFoundError:
            pass
        raise


def current_umask():
    mask = os.umask(0)  # the only way to read it is to set it
    os.umask(mask)
    return mask


def prepare_output(directory):
    try:
        os.makedirs(directory, exist_ok=True)
    except OSError as e:
        raise InputError(f"{directory}: cannot create the output directory: {e}") from None
    if not os.access(directory, os.W_OK | os.X_OK):
        raise InputError(f"{directory}: the output directory is not writable")


class Parser(argparse.ArgumentParser):
    # Usage errors are bad input too: the same one-line message and exit code 1.
    def error(self, message):
        usage = self.format_usage().strip().removeprefix("usage: ")
        sys.stderr.write(f"error: {message} (usage: {usage})\n")
        sys.exit(1)


def parse_args(argv):
    parser = Parser(description="Write PNG figures from an xtfc driver's output directory.")
    parser.add_argument("dir", metavar="DIR", help="the driver's --output_dir")
    parser.add_argument("--out", metavar="OUTDIR",
                        help="where to write the PNGs (default: DIR)")
    return parser.parse_args(argv)


def say(line):
    """One progress line; a reader that went away (| head) must not stop the figures."""
    try:
        print(line, flush=True)
    except BrokenPipeError:
        # Later prints, and the interpreter's flush at exit, go nowhere instead of failing.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


def run(args):
    if not os.path.isdir(args.dir):
        raise InputError(f"{args.dir}: no such directory")
    inputs = load_inputs(args.dir, load_summary(args.dir))
    out = args.out if args.out is not None else args.dir
    prepare_output(out)
    for name, draw in FIGURES:
        try:
            fig = draw(inputs)
        except Skip as why:
            say(f"skipped {name}: {why}")
            continue
        path = os.path.join(out, name)
        try:
            save_atomically(fig, path)
        except OSError as e:
            raise InputError(f"{path}: cannot write: {e}") from None
        say(path)


def main(argv=None):
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        run(args)
    except InputError as e:
        sys.stderr.write(f"error: {e}\n")
        return 1
    except Exception as e:  # noqa: BLE001 - the contract is one line, never a traceback
        sys.stderr.write(f"error: unexpected failure: {type(e).__name__}: {e}\n")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
