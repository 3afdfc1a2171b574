"""Results of a comparison: the KPI table, every trajectory, a plot, and saving/loading.

Besides CSV (:meth:`Results.save`), results go to Parquet (:meth:`Results.to_parquet`, read
back by :meth:`Results.load` or :meth:`Results.from_parquet`) and to an ``xarray.Dataset``
(:meth:`Results.to_xarray`); both carry the unit of every column. They need the ``analysis``
extra (pyarrow, xarray), imported only when called.
"""
from __future__ import annotations

import importlib
import json
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

import plants
from plants.spec import PlantSpec
from plants.spec_json import spec_from_json, spec_to_json

from .metrics import add_regret, is_fallback_column, kpi_units
from .plot_text import kpi_in_words, scenario_in_words
from .trajectory import trajectory_units

__all__ = ["Results"]

ID_COLUMNS = ["plant", "scenario", "controller"]

#: Parquet schema metadata key of the units, JSON ``{column: unit}``.
PARQUET_UNITS_KEY = b"units"
#: The key under which pandas keeps ``DataFrame.attrs`` in Parquet (``pandas.read_parquet``
#: gives them back): the units go there too, as ``attrs["units"]``.
_PANDAS_ATTRS_KEY = b"PANDAS_ATTRS"


def _optional(module: str, what: str):
    """``module``, imported now, or an ImportError naming the extra that installs it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ImportError(f"{what} needs {module.split('.')[0]}: pip install "
                          "'hvac-control-toolkit[analysis]' (or pip install -e \".[analysis]\" "
                          "in a checkout)") from exc


class Results:
    """KPIs and trajectories of every controller × scenario.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per (plant, scenario, controller) with the KPI columns of
        :mod:`toolkit.metrics`, plus ``steps`` and ``wall_s``.
    trajectories : pandas.DataFrame
        Every step of every rollout (long format; the identifying columns come first).
    errors : dict
        ``{(plant, scenario, controller): message}`` of rollouts that failed.
    specs : dict
        ``{plant name: PlantSpec}`` of the plants in ``table`` (of the last rollout where
        one plant ran with several options): what the plot and the units read, so results
        need no plant registry.
    """

    def __init__(self, table: pd.DataFrame, trajectories: pd.DataFrame,
                 errors: dict | None = None, specs: dict | None = None):
        # fallback counts stay integers where some controllers have none (NaN would make
        # them floats), however the table was made or read back
        counts = {c: "Int64" for c in table.columns if is_fallback_column(c)}
        self.table = table.astype(counts) if counts else table
        self.trajectories = trajectories
        self.errors = dict(errors or {})
        self.specs = dict(specs or {})

    def spec(self, plant: str) -> PlantSpec:
        """The spec of ``plant``, as the results carry it.

        Results saved before specs were kept fall back to the plant registry.
        """
        if plant in self.specs:
            return self.specs[plant]
        if plant in plants.names():
            return plants.plant_class(plant).plant_spec
        raise ValueError(f"these results carry no spec of plant {plant!r} (saved by an older "
                         "version) and it is not a registered plant")

    def units(self) -> dict:
        """``{"kpis": {column: unit}, "trajectories": {column: unit}}`` of every column, from
        the specs; a column that has different units on different plants shows them joined
        by " | "."""
        def merged(per_plant):
            out = {}
            for units in per_plant:
                for column, unit in units.items():
                    seen = out.setdefault(column, [])
                    if unit not in seen:
                        seen.append(unit)
            return {c: " | ".join(u for u in us if u) for c, us in out.items()}

        names = list(dict.fromkeys(self.table["plant"])) if not self.table.empty else []
        specs = [self.spec(p) for p in names]
        return {"kpis": merged(kpi_units(s, self.table.columns) for s in specs),
                "trajectories": merged(trajectory_units(s, self.trajectories.columns)
                                       for s in specs)}

    def __repr__(self) -> str:
        return (f"Results({len(self.table)} rollouts, {len(self.trajectories)} steps"
                + (f", {len(self.errors)} failed" if self.errors else "") + ")")

    def summary(self, columns=("daily_avg_power_kw", "tvr", "energy_kwh", "hvac_energy_kwh",
                               "comfort_violation_kh", "pue", "ite_air_deficit",
                               "clipped_steps",
                               "decision_ms_mean", "regret_vs_oracle", "comfort_regret_kh")
                ) -> pd.DataFrame:
        """The KPI table indexed by plant, scenario and controller, with the main columns.

        Regret columns appear only when an oracle was part of the comparison, and the
        ``fallback_<kind>_steps`` counts (after the others) only where some controller fell
        back.
        """
        cols = [c for c in columns if c in self.table.columns
                and not (c in ("regret_vs_oracle", "comfort_regret_kh")
                         and self.table[c].isna().all())]
        cols += [c for c in self.table.columns if is_fallback_column(c) and c not in cols
                 and self.table[c].fillna(0).gt(0).any()]
        return self.table.set_index(ID_COLUMNS)[cols]

    # ---------------------------------------------------------------------------- plot
    def plot(self, scenario: str | None = None, plant: str | None = None,
             kpis=("daily_avg_power_kw", "tvr")):
        """Zone temperatures with the comfort band, total power, and KPI bars.

        Parameters
        ----------
        scenario, plant : str, optional
            Which rollouts to draw in the time plots; default the first of each. The KPI bars
            show that plant and scenario too.
        kpis : sequence of str
            KPI columns drawn as bars.

        Returns
        -------
        matplotlib.figure.Figure
        """
        import matplotlib.pyplot as plt   # falls back to a file backend without a display

        if self.table.empty:
            raise ValueError("no successful rollouts to plot")
        plant = plant or self.table["plant"].iloc[0]
        scenario = scenario or self.table.loc[self.table["plant"] == plant, "scenario"].iloc[0]
        spec = self.spec(plant)
        traj = self.trajectories[(self.trajectories["plant"] == plant)
                                 & (self.trajectories["scenario"] == scenario)]
        if traj.empty:
            raise ValueError(f"no trajectory for plant {plant!r}, scenario {scenario!r}")
        zones = list(spec.comfort_band)
        kpis = [k for k in kpis if k in self.table.columns]
        n_rows = len(zones) + 2
        fig, axes = plt.subplots(n_rows, 1, figsize=(11, 2.4 * n_rows + 0.6), squeeze=False)
        axes = axes[:, 0]
        controllers = list(dict.fromkeys(traj["controller"]))
        # Colour and line style both change from one controller to the next, and earlier
        # ones are drawn wider: controllers that act alike (lqr, lqr+kalman) stay visible.
        styles = {c: dict(color=f"C{i % 10}", ls=("-", "--", ":", "-.")[i % 4],
                          lw=1.6 - 0.8 * i / max(len(controllers) - 1, 1))
                  for i, c in enumerate(controllers)}
        unit = dict(zip(spec.observation_names, spec.observation_units))
        days = traj["time_s"] / 86400.0
        for ax, zone in zip(axes, zones):
            lo, hi = spec.comfort_band[zone]
            for c in controllers:
                part = traj["controller"] == c
                ax.plot(days[part], traj.loc[part, zone], label=c, **styles[c])
            ax.axhspan(lo, hi, color="green", alpha=0.1, label="comfort band")
            learning = traj[traj["phase"] == "train"] if "phase" in traj else traj.iloc[:0]
            if not learning.empty:
                ax.axvspan(learning["time_s"].min() / 86400.0, learning["time_s"].max() / 86400.0,
                           color="grey", alpha=0.12, label="learning (not scored)")
            ax.set_ylabel(f"{zone} [{unit[zone]}]")
        ax = axes[len(zones)]
        for c in controllers:
            part = traj["controller"] == c
            total = traj.loc[part, list(spec.power_observations)].sum(axis=1) / 1000.0
            ax.plot(days[part], total, label=c, **styles[c])
        ax.set_ylabel("total power [kW]")
        ax.set_xlabel("day of the year")
        # One legend for every time panel (same colours and styles), above them, off the data,
        # under the title; heights in inches of the figure.
        height = fig.get_figheight()
        handles, labels = axes[0].get_legend_handles_labels()
        legend_rows = -(-len(labels) // 5)
        fig.suptitle(f"{spec.description}: {scenario_in_words(scenario)}",
                     y=1.0 - 0.08 / height, va="top", fontsize=11)
        fig.legend(handles, labels, loc="upper center", ncol=min(len(labels), 5), fontsize=8,
                   frameon=False, bbox_to_anchor=(0.5, 1.0 - 0.4 / height))
        ax = axes[-1]
        rows = self.table[(self.table["plant"] == plant) & (self.table["scenario"] == scenario)]
        rows = rows.set_index("controller").reindex(controllers)
        units = kpi_units(spec, kpis)
        x = np.arange(len(controllers))
        width = 0.8 / max(len(kpis), 1)
        for j, k in enumerate(kpis):
            values = rows[k].to_numpy(dtype=float)
            scale = np.nanmax(np.abs(values)) or 1.0
            bars = ax.bar(x + j * width, values / scale, width,
                          label=f"{kpi_in_words(k, units.get(k, ''))}, bars relative to "
                                f"the largest, {scale:.3g}")
            ax.bar_label(bars, labels=[f"{v:.3g}" for v in values], fontsize=7)
        ax.set_xticks(x + width * (len(kpis) - 1) / 2, controllers, fontsize=8)
        ax.set_ylabel("share of the largest")
        ax.set_ylim(0, 1.25)
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=1,
                  frameon=False)
        fig.tight_layout(rect=(0, 0, 1, 1.0 - (0.42 + 0.17 * legend_rows) / height))
        plt.close(fig)      # returned, not left open: a notebook shows it once
        return fig

    # ------------------------------------------------------------------------ save / load
    def save(self, directory) -> Path:
        """Write ``kpis.csv``, ``trajectories.csv.gz``, ``comparison.png``, ``errors.json``,
        ``specs.json`` (each plant's spec, :mod:`plants.spec_json`) and ``units.json`` (the
        unit of every column of both tables, :meth:`units`).

        Returns the directory.
        """
        import matplotlib.pyplot as plt

        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        self.table.to_csv(out / "kpis.csv", index=False)
        self.trajectories.to_csv(out / "trajectories.csv.gz", index=False)
        self._write_errors_and_specs(out)
        units = self.units() if not self.table.empty else {"kpis": {}, "trajectories": {}}
        (out / "units.json").write_text(json.dumps(units, indent=1, ensure_ascii=False))
        if not self.table.empty:
            fig = self.plot()
            fig.savefig(out / "comparison.png", dpi=110)
            plt.close(fig)
        return out

    @classmethod
    def load(cls, directory) -> "Results":
        """Read results written by :meth:`save`, or every rollout of a sweep's store.

        A directory holding a :class:`~toolkit.store.ResultStore` (``toolkit-store.json``) is
        read with :meth:`from_store`, one holding ``kpis.parquet`` and no ``kpis.csv`` (what
        :meth:`to_parquet` wrote) with :meth:`from_parquet`; otherwise it must hold what
        :meth:`save` wrote.
        """
        src = Path(directory)
        from .store import is_store
        if is_store(src):
            return cls.from_store(src)
        if not (src / "kpis.csv").exists() and (src / "kpis.parquet").exists():
            return cls.from_parquet(src)
        if not (src / "kpis.csv").exists():
            raise FileNotFoundError(f"{src} holds no saved results (kpis.csv or kpis.parquet "
                                    "missing)")
        table = pd.read_csv(src / "kpis.csv")
        traj_path = src / "trajectories.csv.gz"
        trajectories = pd.read_csv(traj_path) if traj_path.exists() else pd.DataFrame()
        return cls(table, trajectories, *cls._read_errors_and_specs(src))

    def _write_errors_and_specs(self, out: Path) -> None:
        """Write ``errors.json`` and ``specs.json`` into ``out`` (:meth:`save`,
        :meth:`to_parquet`)."""
        (out / "errors.json").write_text(json.dumps(
            [{"plant": p, "scenario": s, "controller": c, "error": e}
             for (p, s, c), e in self.errors.items()], indent=2))
        (out / "specs.json").write_text(json.dumps(
            {name: spec_to_json(spec) for name, spec in self.specs.items()}, indent=1,
            ensure_ascii=False, allow_nan=False))

    @staticmethod
    def _read_errors_and_specs(src: Path) -> tuple[dict, dict]:
        """``(errors, specs)`` from ``errors.json`` and ``specs.json`` in ``src``; empty for
        a file that is absent."""
        errors = {}
        if (src / "errors.json").exists():
            for e in json.loads((src / "errors.json").read_text()):
                errors[(e["plant"], e["scenario"], e["controller"])] = e["error"]
        specs = {}
        if (src / "specs.json").exists():             # absent in results of older versions
            specs = {name: spec_from_json(data)
                     for name, data in json.loads((src / "specs.json").read_text()).items()}
        return errors, specs

    # --------------------------------------------------------------------- Parquet
    def to_parquet(self, directory) -> Path:
        """Write the KPI table and the trajectories as Parquet files, with their units.

        Writes ``kpis.parquet`` and ``trajectories.parquet`` (pyarrow, snappy-compressed,
        without the pandas index), and ``errors.json`` and ``specs.json`` as :meth:`save`
        does. Each Parquet file's schema metadata holds the unit of each of its columns
        (:meth:`units`) as JSON ``{column: unit}`` under the key ``units``, readable by any
        Parquet reader; ``pandas.read_parquet`` also gives them as ``DataFrame.attrs["units"]``.
        Read the directory back with :meth:`load` or :meth:`from_parquet`.

        Parameters
        ----------
        directory : str or path
            The directory to write into; created with its parents where missing. Files of
            the same names in it are replaced.

        Returns
        -------
        pathlib.Path
            The directory.

        Raises
        ------
        FileExistsError
            When ``directory`` is an existing file.
        ImportError
            Without pyarrow (the ``analysis`` extra).

        Examples
        --------
        >>> results.to_parquet("out")                                 # doctest: +SKIP
        >>> pandas.read_parquet("out/kpis.parquet").attrs["units"]["energy_kwh"]  # doctest: +SKIP
        'kWh'
        """
        pa = _optional("pyarrow", "Results.to_parquet")
        pq = _optional("pyarrow.parquet", "Results.to_parquet")
        out = Path(directory)
        if out.exists() and not out.is_dir():
            raise FileExistsError(f"{out} is a file; to_parquet writes a directory "
                                  "(kpis.parquet, trajectories.parquet, errors.json, specs.json)")
        units = self.units()
        out.mkdir(parents=True, exist_ok=True)
        for name, frame, frame_units in (("kpis", self.table, units["kpis"]),
                                         ("trajectories", self.trajectories,
                                          units["trajectories"])):
            table = pa.Table.from_pandas(frame, preserve_index=False)
            text = json.dumps(frame_units, ensure_ascii=False)
            table = table.replace_schema_metadata({
                **(table.schema.metadata or {}), PARQUET_UNITS_KEY: text.encode(),
                _PANDAS_ATTRS_KEY: json.dumps({"units": frame_units},
                                              ensure_ascii=False).encode()})
            pq.write_table(table, out / f"{name}.parquet")
        self._write_errors_and_specs(out)
        return out

    @classmethod
    def from_parquet(cls, directory) -> "Results":
        """Read results written by :meth:`to_parquet`.

        Parameters
        ----------
        directory : str or path
            A directory holding ``kpis.parquet`` (and usually ``trajectories.parquet``,
            ``errors.json``, ``specs.json``; each one absent reads as empty).

        Returns
        -------
        Results
            Table and trajectories as they were written (same columns, dtypes and values),
            with the errors and specs, so :meth:`units` gives the units that were stored. The
            frames carry no ``attrs``.

        Raises
        ------
        FileNotFoundError
            When ``directory`` holds no ``kpis.parquet``.
        ImportError
            Without pyarrow (the ``analysis`` extra).
        """
        pq = _optional("pyarrow.parquet", "Results.from_parquet")
        src = Path(directory)
        if not (src / "kpis.parquet").is_file():
            raise FileNotFoundError(f"{src} holds no Parquet results (kpis.parquet missing)")
        def read(path):
            frame = pq.read_table(path).to_pandas() if path.exists() else pd.DataFrame()
            return pd.DataFrame() if frame.shape == (0, 0) else frame   # as it was written

        table, trajectories = read(src / "kpis.parquet"), read(src / "trajectories.parquet")
        return cls(table, trajectories, *cls._read_errors_and_specs(src))

    # ---------------------------------------------------------------------- xarray
    def to_xarray(self):
        """The trajectories and the KPIs as one ``xarray.Dataset``, with units.

        Dimensions: ``plant``, ``scenario``, ``controller`` (in the order they first appear
        in the table), ``code_version`` too where the table has that column (results read
        from a sweep's store), and ``step`` (the control step, 0 at the start of the
        rollout, learning days included).

        - Every trajectory column is a variable over all of them, NaN where a rollout has no
          such step or column (a shorter scenario, another plant's signals, a failed
          rollout); ``time_s`` (seconds from the start of the year) is a coordinate over the
          same dimensions, for plotting against time.
        - Every KPI column is a variable over the identifying dimensions only (no ``step``):
          ``ds["energy_kwh"].sel(controller="pid")``. Tell the two kinds apart by their
          dimensions: ``[v for v in ds.data_vars if "step" not in ds[v].dims]`` are the KPIs.

        Every variable and the ``step`` and ``time_s`` coordinates carry ``attrs["units"]``,
        the unit :meth:`units` gives (``"-"``: dimensionless, ``""``: none known, e.g. the
        phase or a disturbance; units that differ between plants are joined by ``" | "``);
        KPI variables also carry ``attrs["long_name"]`` (the words of the plot's bars), which
        xarray's plots use in their labels.

        Returns
        -------
        xarray.Dataset

        Raises
        ------
        ValueError
            When a KPI column has the name of a trajectory column, or two rows (or two steps)
            share their identifying columns.
        ImportError
            Without xarray (the ``analysis`` extra).
        """
        xr = _optional("xarray", "Results.to_xarray")
        ids = [c for c in (*ID_COLUMNS, "code_version") if c in self.table.columns]
        units = self.units()
        traj = self.trajectories
        if not traj.empty:
            missing = [c for c in ids + ["step"] if c not in traj.columns]
            if missing:
                raise ValueError(f"the trajectories lack the columns {missing}")
            clash = sorted(set(self.table.columns).intersection(traj.columns) - set(ids))
            if clash:
                raise ValueError(f"KPI columns {clash} have the names of trajectory columns; "
                                 "one Dataset cannot hold both (rename one)")
        for what, frame, index in (("KPI table", self.table, ids),
                                   ("trajectories", traj, ids + ["step"])):
            if not frame.empty and frame.duplicated(index).any():
                first = frame.loc[frame.duplicated(index), index].iloc[0].tolist()
                raise ValueError(f"the {what} have several rows for {dict(zip(index, first))}")
        order = {c: list(dict.fromkeys([*self.table[c], *(traj[c] if not traj.empty else [])]))
                 for c in ids}
        ds = xr.Dataset.from_dataframe(self.table.set_index(ids)).reindex(order)
        for name in ds.data_vars:
            ds[name].attrs.update(units=units["kpis"].get(name, ""),
                                  long_name=kpi_in_words(name))
        if not traj.empty:
            steps = xr.Dataset.from_dataframe(traj.set_index(ids + ["step"])).reindex(order)
            for name in steps.variables:
                if name not in ids:
                    steps[name].attrs["units"] = units["trajectories"].get(name, "")
            if "time_s" in steps:
                steps = steps.set_coords("time_s")
            ds = steps.assign({name: ds[name] for name in ds.data_vars})
        return ds

    @classmethod
    def from_store(cls, store, code_version: str | None = None,
                   trajectories: bool = True, damaged: str = "raise") -> "Results":
        """Every rollout in a sweep's result store (see :mod:`toolkit.store`), verified.

        Parameters
        ----------
        store : str, path or ResultStore
            The store's directory.
        code_version : str, optional
            Only rollouts of this code version; by default all, told apart by the table's
            ``code_version`` column.
        trajectories : bool
            Read the trajectories too (False reads only the small JSON records: the table).
        damaged : {"raise", "skip"}
            What to do with damaged files (:meth:`~toolkit.store.ResultStore.problems`):
            raise :class:`~toolkit.store.StoreDamaged` naming every one, or leave those
            rollouts out with a warning that names them.

        Returns
        -------
        Results
            Rows sorted by plant, scenario, controller and code version, with the regret
            columns (an oracle counts for rows of its own code version); no errors (failed
            rollouts are not stored).
        """
        from .store import ResultStore, StoreDamaged

        if damaged not in ("raise", "skip"):
            raise ValueError(f"damaged must be 'raise' or 'skip', got {damaged!r}")
        store = store if isinstance(store, ResultStore) else ResultStore(store, create=False)
        found = store.damaged()
        if found and damaged == "raise":
            raise StoreDamaged(store, found)
        if found:
            warnings.warn(str(StoreDamaged(store, found)), stacklevel=2)
        keys, rows = [], []
        for key in store.keys():
            if key in found:
                continue
            record = store.record(key)
            if code_version is None or record["code_version"] == code_version:
                keys.append(key)
                rows.append({**store.row(key), "code_version": record["code_version"]})
        table = pd.DataFrame(rows, columns=None if rows else ID_COLUMNS)
        order = (table.sort_values(ID_COLUMNS + ["code_version"], kind="stable").index
                 if rows else [])
        table = table.loc[order].reset_index(drop=True)
        if rows:
            table = add_regret(table)
        trajs = []
        for i in order if trajectories else []:
            trajectory = store.trajectory(keys[i])
            trajectory.insert(3, "code_version", table.loc[len(trajs), "code_version"])
            trajs.append(trajectory)
        specs = {}
        for key in keys:
            spec = store.spec(key)
            if spec is not None:
                specs[spec.name] = spec
        return cls(table, pd.concat(trajs, ignore_index=True) if trajs else pd.DataFrame(),
                   specs=specs)
