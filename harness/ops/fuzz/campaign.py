"""A fuzz campaign: K search lanes on Dask, their results gathered into one output directory.

Hypothesis searches sequentially, so a campaign runs K independent lanes
(:mod:`harness.ops.fuzz.search`), one per Dask worker, each seeded from ``--seed`` and its lane
number; every lane runs its cases' engines one after another, each in its own child process.  The
driver (this process) owns the output directory: lanes send their results as messages through a
Dask queue (or straight to the driver when ``workers = 0``, a single lane in this process), so a
cluster's workers need no access to the directory.  The signatures of the findings already shrunk
are shared with the lanes (a Dask variable), so a finding is shrunk once per campaign.

Outputs in ``DIR``:

* ``fuzz.csv``: one row per case run and engine (appended as cases finish; kept across runs);
* ``findings/<kind>-<engine>.toml``: the smallest case of each finding, a scenario file whose
  comment header gives the one-line classification and every engine's numbers;
* ``findings.json``: the findings registry; ``fuzz.json``: the campaign runs and their settings;
* ``index.html``: counts per classification, the findings, each engine's errors against case size;
* ``hypothesis/`` and ``hypothesis.keys``: the example database (:mod:`harness.ops.fuzz.database`).

Running again with the same ``DIR`` resumes: lane 0 first replays the stored examples (the findings
of earlier runs), then every lane searches on, with new seeds and those findings known.

A campaign whose own code fails (the mission generator, the classifier, a search lane, this driver,
the report; :mod:`harness.ops.fuzz.failure`), or that generated no case, ends as *failed*: its
first failure is ``Campaign.failure``, a row of ``fuzz.csv`` (phase ``campaign``, status ``campaign
failed``, the line as message), the run's ``status`` and ``failure`` in ``fuzz.json`` and a banner
on the page.  Engine failures stay findings.
"""
from __future__ import annotations

import csv
import html
import json
import math
import time
import uuid
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from harness.errors import UsageError
from harness.ops.fuzz.classify import DESCRIPTIONS, KINDS
from harness.ops.fuzz.database import CampaignDatabase
from harness.ops.fuzz.failure import CampaignAbort, CampaignFailure
from harness.ops.fuzz.search import DEFAULT_SHRINK_CASES, LaneTask, merge_known, run_lane
from harness.ops.fuzz.strategies import GeneratorOptions

CSV_COLUMNS = ["campaign", "case", "lane", "round", "phase", "kind", "modules", "bodies", "stages", "events",
               "moving_joints", "stowed", "engine", "status", "attitude_error_deg", "torque_error_Nm",
               "torque_error_rel", "momentum_drift_rel", "event_momentum_jump_rel", "wall_time_s", "findings", "message"]
REFRESH_S = 60.0  # index.html and fuzz.json are rewritten this often while a campaign runs
FAILED_PHASE, FAILED_STATUS = "campaign", "campaign failed"  # fuzz.csv's row of a failed campaign
STOP_WAIT_S = 120.0  # how long a failed campaign waits for its other lanes to stop (after their case)


@dataclass
class CampaignConfig:
    out_dir: Path
    specs: list  # EngineSpec, the reference first
    tolerances: object  # harness.results.compare.Tolerances
    budget_s: float | None = None  # wall time of the search
    cases: int | None = None  # generated cases over all lanes
    seed: int = 0
    scheduler: str | None = None  # a Dask scheduler address (default: a local cluster)
    workers: int = 2  # lanes (local cluster worker processes); 0: one lane in this process
    timeout_s: float | None = 300.0  # per engine run
    shrink_cases: int = DEFAULT_SHRINK_CASES  # cases run while one round shrinks
    shrink_seconds: float | None = None  # wall time of one round's shrink (none: the count alone)
    options: GeneratorOptions = field(default_factory=GeneratorOptions)


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _fmt(v) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return str(v)


# ---------------------------------------------------------------------------------------------- channels


class LocalChannel:
    """Messages straight to the driver (a lane in the driver's process); once the campaign has
    failed (the driver's own code too), the lane is stopped by a :class:`CampaignAbort`."""

    def __init__(self, campaign: "Campaign"):
        self.campaign = campaign

    def emit(self, message: dict) -> None:
        self.campaign.handle(message)
        if self.campaign.failure is not None and message.get("type") != "failure":
            raise CampaignAbort(self.campaign.failure)

    def stopped(self) -> bool:
        return self.campaign.failure is not None

    def known(self) -> dict:
        return dict(self.campaign.known)


class DaskChannel:
    """Messages through a named Dask queue; the known findings from a named Dask variable; a named
    Dask event set by the driver when the campaign has failed (the lanes stop before their next case)."""

    def __init__(self, queue_name: str, known_name: str, stop_name: str | None = None):
        self.queue_name, self.known_name, self.stop_name = queue_name, known_name, stop_name
        self._queue = self._known = self._stop = None

    def __getstate__(self):
        return {"queue_name": self.queue_name, "known_name": self.known_name, "stop_name": self.stop_name}

    def __setstate__(self, state):
        self.__init__(state["queue_name"], state["known_name"], state.get("stop_name"))

    def stopped(self) -> bool:
        if self.stop_name is None:
            return False
        from distributed import Event

        if self._stop is None:
            self._stop = Event(self.stop_name)
        try:
            return bool(self._stop.is_set())
        except Exception:  # noqa: BLE001 - no answer from the scheduler: go on (the driver cancels)
            return False

    def emit(self, message: dict) -> None:
        from distributed import Queue

        if self._queue is None:
            self._queue = Queue(self.queue_name)
        self._queue.put(message)

    def known(self) -> dict:
        from distributed import Variable

        if self._known is None:
            self._known = Variable(self.known_name)
        try:
            return {sig: tuple(size) for sig, size in (self._known.get(timeout=30) or [])}
        except Exception:  # noqa: BLE001 - no variable yet: nothing known
            return {}


def lane_task(task: LaneTask, channel) -> dict:
    """A lane as a Dask task."""
    return run_lane(task, channel)


# ---------------------------------------------------------------------------------------------- driver


class Campaign:
    """The driver's state: the output directory, the findings registry, counts and progress."""

    def __init__(self, config: CampaignConfig, log=print):
        self.config = config
        self.log = log
        self.out = Path(config.out_dir)
        self.id = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        self.started = time.monotonic()
        self.counts = {"cases": 0, "engine_runs": 0, "shrink_cases": 0, "replay_cases": 0, "confirm_cases": 0,
                       "rejected": 0, "findings": 0}
        self.rejections: dict[str, int] = {}
        self.notes: list[str] = []
        self.lanes: list[dict] = []
        self.failure: CampaignFailure | None = None
        self.prepare()

    # --- directory
    def prepare(self) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / "findings").mkdir(exist_ok=True)
        self.info_file = self.out / "fuzz.json"
        self.info = json.loads(self.info_file.read_text()) if self.info_file.is_file() else {"runs": []}
        generator = asdict(self.config.options)
        if self.info.get("generator") not in (None, generator):
            raise UsageError(f"--out {self.out}: its example database was made with other generator settings "
                             f"({self.info['generator']}); use another directory or the same settings")
        self.info["generator"] = generator
        self.registry_file = self.out / "findings.json"
        self.registry: dict[str, dict] = json.loads(self.registry_file.read_text()) if self.registry_file.is_file() else {}
        self.known: dict[str, tuple] = {sig: tuple(r.get("size", ())) for sig, r in self.registry.items()}
        self.csv_file = self.out / "fuzz.csv"
        if self.csv_file.is_file():
            with open(self.csv_file, newline="") as f:
                header = next(csv.reader(f), None)
            if header != CSV_COLUMNS:
                raise UsageError(f"--out {self.out}: fuzz.csv has other columns than this harness writes")
        else:
            with open(self.csv_file, "w", newline="") as f:
                csv.writer(f).writerow(CSV_COLUMNS)
        self.database = CampaignDatabase(self.out)
        self.run_info = {"id": self.id, "started": _now(), "engines": [s.label for s in self.config.specs],
                         "tolerances": str(self.config.tolerances.path), "seed": self.config.seed,
                         "budget_s": self.config.budget_s, "cases": self.config.cases,
                         "scheduler": self.config.scheduler or ("in-process" if self.config.workers == 0 else "local"),
                         "workers": self.config.workers, "timeout_s": self.config.timeout_s,
                         "shrink_cases": self.config.shrink_cases, "shrink_seconds": self.config.shrink_seconds,
                         "stored_examples": self.database.count(), "status": "running"}
        self.info["runs"].append(self.run_info)
        self.last_refresh = time.monotonic()

    def add_lane(self, result: dict) -> None:
        """A lane's result; a lane that ended on a failure of the campaign's own code fails the campaign."""
        self.lanes.append(result)
        if result.get("failure"):
            self.record_failure(CampaignFailure(result["failure"]))

    # --- failure
    def record_failure(self, failure: CampaignFailure, lane: int | str = "") -> None:
        """The campaign failed: the first failure is the campaign's (a row of fuzz.csv, the run's
        status); later ones are notes."""
        if self.failure is not None:
            if str(failure) != str(self.failure) and str(failure) not in self.notes:
                self.notes.append(str(failure))
            return
        self.failure = failure
        self.run_info.update(status="failed", failure=str(failure))
        try:
            with open(self.csv_file, "a", newline="") as f:
                row = dict.fromkeys(CSV_COLUMNS, "")
                row.update(campaign=self.id, lane=lane, phase=FAILED_PHASE, status=FAILED_STATUS, message=str(failure))
                csv.writer(f).writerow([row[c] for c in CSV_COLUMNS])
        except OSError as exc:  # the failure line still reaches fuzz.json, the page and stderr
            self.notes.append(f"fuzz.csv: the failure row could not be written: {exc}")

    def finish(self) -> None:
        """The run's end: a campaign that generated no case is a failure; the summary files."""
        if self.failure is None and self.run_info.get("status") != "interrupted":
            c = self.config
            if self.counts["cases"] == 0:
                why = ""
                if self.counts["rejected"]:
                    top = max(self.rejections.items(), key=lambda kv: kv[1])[0]
                    why = f" ({self.counts['rejected']} draw(s) rejected, most often: {top})"
                elif c.budget_s is not None:
                    why = f" (its {c.budget_s:g} s budget ended before the first case)"
                self.record_failure(CampaignFailure(f"fuzz: the campaign generated no case{why}"))
            else:
                if c.cases is not None and self.counts["cases"] < c.cases:
                    text = f"{self.counts['cases']} of the {c.cases} case(s) asked for were generated"
                    self.notes.append(text)
                    self.log(f"note: {text}")
                self.run_info["status"] = "ok"
        self.write_summary()

    # --- messages
    def handle(self, message: dict) -> None:
        try:
            self._handle(message)
        except Exception as exc:  # noqa: BLE001 - the driver's own failure ends the campaign
            self.record_failure(CampaignFailure.of("the campaign driver", exc))

    def _handle(self, message: dict) -> None:
        kind = message.get("type")
        if kind == "failure":
            self.record_failure(CampaignFailure(message["text"]), message.get("lane", ""))
        elif kind == "db":
            self.database.apply_change(message)
        elif kind == "case":
            self.on_case(message)
        elif kind == "rejected":
            self.counts["rejected"] += 1
            reason = message["reason"].split(": ", 1)[-1][:120]
            self.rejections[reason] = self.rejections.get(reason, 0) + 1
        elif kind == "finding":
            self.on_finding(message)
        elif kind == "note":
            self.notes.append(message["text"])
            self.log(f"note: {message['text']}")
        if time.monotonic() - self.last_refresh > REFRESH_S:
            self.write_summary()

    def on_case(self, m: dict) -> None:
        phase = m["phase"]
        self.counts["cases" if phase == "search" else f"{phase}_cases"] += 1
        self.counts["engine_runs"] += len(m["engines"])
        with open(self.csv_file, "a", newline="") as f:
            w = csv.writer(f)
            for r in m["rows"]:
                kinds = ";".join(r["findings"])
                w.writerow([self.id, m["case"], m["lane"], m["round"], phase, m["kind"], m["modules"], m["bodies"],
                            m["stages"], m["events"], m["moving"], m["stowed"], r["engine"], r["status"],
                            r["attitude_error_deg"], r["torque_error_Nm"], r["torque_error_rel"], r["momentum_drift_rel"],
                            r["event_momentum_jump_rel"], r["wall_time_s"], kinds, r["message"]])
        n = self.counts["cases"] + self.counts["shrink_cases"] + self.counts["replay_cases"] + self.counts["confirm_cases"]
        size = (f"{m['kind']} of {m['modules']} module{'s' if m['modules'] != 1 else ''} ({m['bodies']} bodies), "
                f"{m['stages']} stage{'s' if m['stages'] != 1 else ''}"
                + (f", {m['events']} event{'s' if m['events'] != 1 else ''}" if m["events"] else ""))
        if m["findings"]:
            what = "; ".join(("" if f["known"] else "NEW ") + f"{f['kind']} {f['who']}" for f in m["findings"])
        else:
            what = "ok"
        self.log(f"case {n:4d} lane {m['lane']} {phase:<7s} {m['case']} {size}: {what} "
                 f"({len(m['engines'])} engines, {m['wall_time_s']:.1f} s)")

    def finding_file(self, m: dict) -> Path:
        return self.out / "findings" / f"{m['slug']}.toml"

    def on_finding(self, m: dict) -> None:
        self.counts["findings"] += 1
        old = self.registry.get(m["signature"])
        path = self.finding_file(m)
        keep_old = old is not None and not m["replayed"] and list(old.get("size", [])) <= list(m["size"])
        if not keep_old:
            path.write_text(finding_toml(m))
            self.registry[m["signature"]] = {
                "signature": m["signature"], "kind": m["kind"], "engine": m["engine"], "who": m["who"],
                "engines": m["engines"], "line": m["line"],
                "origin": m["origin"], "file": str(path.relative_to(self.out)), "case": m["case"], "size": m["size"],
                "modules": m["modules"], "bodies": m["bodies"], "stages": m["stages"], "events": m["events"],
                "campaign": self.id, "found": _now(),
                "status": ("still fails (replayed)" if m["replayed"] else "new")
                          + ("; flaky (passed when Hypothesis replayed it)" if m.get("flaky") else "")
                          + ("; shrink stopped at its limit" if m.get("shrink_cut") else "")
                          + ("" if m["reproduced"] else "; not reproduced in the all-engine run"),
                "other_findings": m["other_findings"]}
            self.write_registry()
        self.known = merge_known(self.known, {m["signature"]: tuple(m["size"])})
        self.publish_known()
        self.log(f"finding: {m['kind']} {m['who']}: {m['line']}")
        self.log(f"  {'replayed' if m['replayed'] else 'shrunk to'} {m['modules']} module(s), {m['stages']} stage(s), "
                 f"{m['events']} event(s) -> {path}")

    def publish_known(self) -> None:
        pass  # the Dask driver shares the set with its lanes

    def write_registry(self) -> None:
        tmp = self.registry_file.with_name(self.registry_file.name + ".tmp")
        tmp.write_text(json.dumps(self.registry, indent=2, default=str))
        tmp.replace(self.registry_file)

    # --- summary files
    def write_info(self) -> None:
        self.run_info.update(ended=_now(), wall_time_s=time.monotonic() - self.started, counts=dict(self.counts),
                             rejections=dict(self.rejections), notes=list(self.notes), lanes=list(self.lanes))
        tmp = self.info_file.with_name(self.info_file.name + ".tmp")
        tmp.write_text(json.dumps(self.info, indent=2, default=str))
        tmp.replace(self.info_file)

    def write_summary(self) -> None:
        """fuzz.json and index.html; a failing report fails the campaign, and the page is then a
        plain one that says so."""
        self.last_refresh = time.monotonic()
        self.write_info()
        try:
            import pandas as pd

            from reports.fuzz_html import render_fuzz

            table = pd.read_csv(self.csv_file, dtype={"case": str, "campaign": str})
            page = render_fuzz(table, list(self.registry.values()), self.info, DESCRIPTIONS)
        except Exception as exc:  # noqa: BLE001 - the report is the campaign's own code
            self.record_failure(CampaignFailure.of("the report", exc))
            self.write_info()
            page = failure_page(self)
        tmp = self.out / "index.html.tmp"
        tmp.write_text(page)
        tmp.replace(self.out / "index.html")

    def lane_tasks(self) -> list[LaneTask]:
        c = self.config
        k = max(1, c.workers)
        snapshot = self.database.snapshot()
        stored = sum(len(v) for v in snapshot.values())
        left = None if c.budget_s is None else max(0.0, c.budget_s - (time.monotonic() - self.started))
        tasks = []
        labels = {s.label for s in c.specs}
        replay_engines = sorted({e for r in self.registry.values() for e in (r.get("engines") or [r.get("engine")])
                                 if e in labels})
        for i in range(k):
            share = None if c.cases is None else c.cases // k + (1 if i < c.cases % k else 0)
            tasks.append(LaneTask(i, c.seed, list(c.specs), c.tolerances, c.options, c.timeout_s, left, share,
                                  c.shrink_cases, c.shrink_seconds, replay=(i == 0 and stored > 0),
                                  snapshot=snapshot if i == 0 else {},
                                  known=tuple(sorted(self.known.items())), replay_engines=tuple(replay_engines),
                                  run_index=len(self.info["runs"]) - 1))
        return tasks


def failure_page(campaign: Campaign) -> str:
    """The page of a campaign whose report failed: the failure line and the counts, plain HTML."""
    c = campaign.counts
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>fuzz campaign (failed)</title>"
            "</head><body>\n<h1>Fuzz campaign: failed</h1>\n"
            f"<p><strong>Campaign failed</strong>: {html.escape(str(campaign.failure))}</p>\n"
            f"<p>Run {html.escape(campaign.id)}: {c['cases']} generated case(s), {c['engine_runs']} engine run(s), "
            f"{c['findings']} finding(s) before the failure; the cases are in <code>fuzz.csv</code>, the findings in "
            "<code>findings.json</code>.  It is no all-clear.</p>\n</body></html>\n")


def finding_toml(m: dict) -> str:
    """A finding's scenario file: comment header (classification, re-run command, numbers) + TOML."""
    lines = [f"# msr-harness fuzz finding: {m['kind']} {m['who']}",
             f"# {m['line']}",
             f"# case {m['case']}: {m['modules']} module(s), {m['bodies']} bodies, {m['stages']} stage(s), "
             f"{m['events']} event(s); {'replayed from the example database' if m['replayed'] else 'shrunk by Hypothesis'}",
             f"# re-run: msr-harness run THIS_FILE.toml --engines {','.join(r['engine'] for r in m['rows'])} --out OUT",
             "#",
             f"# {'engine':<12s} {'status':<9s} {'attitude_err_deg':>16s} {'torque_err_Nm':>13s} {'torque_err_rel':>14s} "
             f"{'mom_drift_rel':>13s} {'event_jump_rel':>14s} {'wall_s':>7s}  findings"]
    for r in m["rows"]:
        lines.append(f"# {r['engine']:<12s} {r['status']:<9s} {_fmt(r['attitude_error_deg']):>16s} "
                     f"{_fmt(r['torque_error_Nm']):>13s} {_fmt(r['torque_error_rel']):>14s} "
                     f"{_fmt(r['momentum_drift_rel']):>13s} {_fmt(r['event_momentum_jump_rel']):>14s} "
                     f"{r['wall_time_s']:7.1f}  {','.join(r['findings']) or '-'}")
        if r["status"] not in ("ok",) and r.get("message"):
            lines.append(f"#   {r['engine']}: {r['message'][:300]}")
    if m.get("flaky"):
        lines.append("# note: flaky: the case passed when Hypothesis replayed it")
    if m.get("shrink_cut"):
        lines.append(f"# note: the shrink stopped at its limit ({m.get('shrink_cases')} shrink case(s)): a smaller "
                     "case may show it too")
    if not m["reproduced"]:
        lines.append("# note: the all-engine run of this case did not show this finding (timing-dependent?)")
    for other in m["other_findings"]:
        lines.append(f"# also in this case: {other}")
    return "\n".join(lines) + "\n" + m["toml"]


class DaskCampaign(Campaign):
    def publish_known(self) -> None:
        if getattr(self, "known_var", None) is not None:
            self.known_var.set([[sig, list(size)] for sig, size in sorted(self.known.items())])


def _local_cluster(n_workers: int):
    from dask.distributed import LocalCluster

    # loopback only, no dashboard, the scheduler's HTTP endpoint on a free port (as sweeps do)
    return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                        dashboard_address=None, scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                        silence_logs=40)


def run_campaign(config: CampaignConfig, log=print) -> Campaign:
    """Run a campaign to its budget; write the outputs (also when interrupted).  A failure of the
    campaign's own code does not raise: it is ``campaign.failure``."""
    if config.workers == 0:
        campaign = Campaign(config, log)
        try:
            task = campaign.lane_tasks()[0]
            log(f"fuzz: 1 lane in this process, engines {', '.join(s.label for s in config.specs)}")
            result = run_lane(task, LocalChannel(campaign))
            campaign.add_lane(result)
        except KeyboardInterrupt:
            campaign.run_info["status"] = "interrupted"
            raise
        except Exception as exc:  # noqa: BLE001 - the driver's own failure
            campaign.record_failure(CampaignFailure.of("the campaign driver", exc))
        finally:
            campaign.finish()
        return campaign
    campaign = DaskCampaign(config, log)
    cluster = client = None
    futures = []
    try:
        from dask.distributed import Client, Event, Queue, Variable, wait

        if config.scheduler:
            where = f"scheduler {config.scheduler}"
            try:
                client = Client(config.scheduler, timeout="30s")
            except Exception as exc:  # noqa: BLE001
                raise CampaignFailure.of(f"connecting to the Dask scheduler {config.scheduler}", exc) from exc
        else:
            where = f"local Dask cluster ({config.workers} worker processes)"
            try:
                cluster = _local_cluster(config.workers)
                client = Client(cluster)
            except Exception as exc:  # noqa: BLE001
                raise CampaignFailure.of("starting the local Dask cluster", exc) from exc
        token = uuid.uuid4().hex[:8]
        queue = Queue(f"msr-fuzz-{token}", client=client)
        campaign.known_var = Variable(f"msr-fuzz-known-{token}", client=client)
        campaign.publish_known()
        stop = Event(f"msr-fuzz-stop-{token}", client=client)
        channel = DaskChannel(queue.name, campaign.known_var.name, stop.name)
        tasks = campaign.lane_tasks()
        log(f"fuzz: {len(tasks)} lane(s) on {where}, engines {', '.join(s.label for s in config.specs)}"
            + (f", replaying {campaign.run_info['stored_examples']} stored example(s)" if tasks[0].replay else ""))
        futures = [client.submit(lane_task, t, channel, pure=False, key=f"msr-fuzz-lane{t.lane}-{token}") for t in tasks]
        while campaign.failure is None:
            items = queue.get(batch=True)
            for message in items:
                campaign.handle(message)
            if not items:
                if all(f.done() for f in futures) and queue.qsize() == 0:
                    break
                time.sleep(0.3)
        if campaign.failure is not None:  # the other lanes stop before their next case
            stop.set()
            try:
                wait(futures, timeout=STOP_WAIT_S)
            except Exception:  # noqa: BLE001 - not all stopped in time: they are cancelled below
                pass
            for message in queue.get(batch=True):  # what they ran before they stopped
                campaign.handle(message)
        for f, t in zip(futures, tasks):
            if campaign.failure is not None and not (f.done() and f.status == "finished"):
                continue  # a failed campaign does not wait for a lane that did not stop in time
            try:
                result = f.result()
            except Exception as exc:  # noqa: BLE001 - a lane lost (its worker died)
                campaign.record_failure(CampaignFailure.of(f"search lane {t.lane}", exc))
                continue
            campaign.add_lane(result)
    except KeyboardInterrupt:
        campaign.run_info["status"] = "interrupted"
        raise
    except CampaignFailure as failure:
        campaign.record_failure(failure)
    except Exception as exc:  # noqa: BLE001 - the driver's own failure
        campaign.record_failure(CampaignFailure.of("the campaign driver", exc))
    finally:
        for f in futures:
            f.cancel()
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        campaign.finish()
    return campaign


def summary_lines(campaign: Campaign) -> list[str]:
    c = campaign.counts
    wall = time.monotonic() - campaign.started
    lines = [f"fuzz: {c['cases']} generated case(s), {c['engine_runs']} engine run(s) "
             f"({c['shrink_cases']} shrink, {c['confirm_cases']} confirmation and {c['replay_cases']} replay case(s)), "
             f"{c['rejected']} rejected draw(s), {wall:.0f} s"]
    seen = [r for r in campaign.registry.values() if r.get("campaign") == campaign.id]
    by_kind = {k: sum(1 for r in seen if r["kind"] == k) for k in KINDS}
    head = "findings before the campaign failed" if campaign.failure is not None else "findings this run"
    lines.append(f"{head}: {len(seen)}" + (" (" + ", ".join(f"{k} {n}" for k, n in by_kind.items() if n) + ")"
                                           if seen else ""))
    for r in sorted(seen, key=lambda r: (KINDS.index(r["kind"]), r["who"])):
        lines.append(f"  {r['kind']} {r['who']}: {r['line']}  [{r['file']}]")
    lines.append(f"wrote {campaign.out}/fuzz.csv, findings.json, fuzz.json, index.html"
                 + (f", {len(seen)} file(s) in findings/" if seen else "")
                 + (" (the campaign is marked failed)" if campaign.failure is not None else ""))
    return lines


