"""Which runs benchmarks/speed_accuracy.py makes: one list for both modes, sizes by mode.

Every case varies its knobs one at a time around a base setting (the scene's defaults), at
each size of its size ladder; ``--quick`` only shortens the ladders and the knob lists
(:data:`QUICK` and :data:`FULL` are the only difference between the modes).
"""

from __future__ import annotations

#: Sizes and knob values per mode.
FULL = {
    "tg_nx": [25, 50, 100], "tg_end_time": 2.0, "tg_knob_nx": [50],
    "pysph_nx": [25, 50, 100],
    "db_a_over_dx": [10, 20, 40, 80], "db_knob_a_over_dx": [20, 40],
    "sw_depth_over_dx": [10, 20, 40], "sw_end_time": 1.0,
    "vgt_rc_over_dx": {2: [4, 8, 16, 32], 3: [2, 4, 6]},
    "vgt_neighbours": {2: [16, 24, 40, 60], 3: [40, 55, 80, 120]},
    "vgt_eps_A": [0.0, 0.25, 0.5, 1.0],
    "ftle_nx": [101, 201, 401, 801], "ftle_neighbours": [4, 8, 12, 20],
    "ftle_dt": [0.2, 0.1, 0.05, 0.025],
    "tc1_spacing": [0.1, 0.07, 0.05, 0.035], "tc1_after": 0.3,
    "throughput_steps": 50,
}
QUICK = {
    "tg_nx": [25, 40], "tg_end_time": 0.3, "tg_knob_nx": [25],
    "pysph_nx": [25],
    "db_a_over_dx": [10, 16], "db_knob_a_over_dx": [10],
    "sw_depth_over_dx": [10, 20], "sw_end_time": 0.5,
    "vgt_rc_over_dx": {2: [4, 8, 16], 3: [2, 4]},
    "vgt_neighbours": {2: [16, 24, 40], 3: [55, 80]},
    "vgt_eps_A": [0.0, 0.5],
    "ftle_nx": [101, 201], "ftle_neighbours": [4, 8, 12],
    "ftle_dt": [0.2, 0.1, 0.05],
    "tc1_spacing": [0.14, 0.12, 0.1], "tc1_after": 0.2,
    "throughput_steps": 10,
}

#: Solver knobs varied one at a time, around the scene's own values (None: the scene's).
#: ``cfl`` 0.25 is the previous default, half the step of today's 0.5 (docs/method.md §1,
#: "Time step"; benchmarks/speed_accuracy_timestep.py is the whole ladder).
SOLVER_KNOBS = {"neighbours": [32, 48], "kernel": ["cubic_spline"], "precision": ["float32"],
                "cfl": [0.25], "c_s_factor": [1.5]}
QUICK_SOLVER_KNOBS = {"neighbours": [32], "kernel": ["cubic_spline"], "precision": ["float32"],
                      "cfl": [0.25], "c_s_factor": [1.5]}
#: The scenes' own c_s, so that c_s can be scaled (the scenes choose c_s >= 10 U).
SCENE_C_S = {"taylor_green_2d": 10.0, "dam_break_2d": 63.0, "still_water_2d": 31.3}
#: Each solver case's base ``numerics.scheme`` (the scene's declared one), set explicitly in
#: every run: ``taylor_green_2d`` declares "corrected", so a run without the key would not be
#: the paper scheme. The other schemes of ``--schemes`` are one-change variants at the knob
#: sizes; the schemes in :data:`LADDER_SCHEMES` also run at every size of the case's ladder.
BASE_SCHEME = {"taylor_green_2d": "corrected", "dam_break_2d": "paper",
               "still_water_2d": "paper", "test_case_1": "paper", "dam_break_3d": "paper"}
LADDER_SCHEMES = {"taylor_green_2d": ["corrected", "paper"]}
PYSPH_SCHEMES = ["wcsph", "tvf", "edac"]


def _base(code="flowstruct", scheme="paper", **settings):
    return {"code": code, "kernel": "wendland_c2", "precision": "float64", "scheme": scheme,
            **settings}


def _knob_variants(base, knobs, scene, schemes):
    """The base, then one change at a time: each knob value, each other scheme."""
    yield base
    for knob, values in knobs.items():
        for value in values:
            if knob == "c_s_factor":
                yield {**base, "c_s": round(SCENE_C_S[scene] * value, 6)}
            else:
                yield {**base, knob: value}
    for scheme in schemes:
        if scheme != base["scheme"]:
            yield {**base, "scheme": scheme}


def _solver_case(case, scene, size_key, sizes, knob_sizes, fixed, sizes_mode, schemes,
                 threads):
    knobs = QUICK_SOLVER_KNOBS if sizes_mode is QUICK else SOLVER_KNOBS
    base_scheme = BASE_SCHEME[scene] if BASE_SCHEME[scene] in schemes else schemes[0]
    ladder = [s for s in LADDER_SCHEMES.get(scene, []) if s in schemes and s != base_scheme]
    for size in sizes:
        base = _base(threads=threads, scheme=base_scheme, **fixed, **{size_key: size})
        variants = _knob_variants(base, knobs, scene, schemes) if size in knob_sizes else \
            [base, *({**base, "scheme": s} for s in ladder)]
        for settings in variants:
            yield case, settings


def _taylor_green(m, args):
    sizes = getattr(args, "tg_nx", None) or m["tg_nx"]  # --tg-nx: our ladder, by hand
    yield from _solver_case("taylor_green", "taylor_green_2d", "nx", sizes,
                            m["tg_knob_nx"], {"end_time": m["tg_end_time"]}, m,
                            args.schemes, args.threads)
    small = m["tg_knob_nx"][0]
    for scheme in [s for s in LADDER_SCHEMES["taylor_green_2d"] if s in args.schemes]:
        yield "taylor_green", _base(nx=small, end_time=m["tg_end_time"], threads=1,
                                    scheme=scheme)
    yield "taylor_green", _base(nx=small, end_time=m["tg_end_time"], threads=args.threads,
                                backend="cuda", scheme=_tg_base(args), **_cuda_skip())
    if args.pysph:
        for scheme in PYSPH_SCHEMES:
            for nx in m["pysph_nx"]:
                yield "pysph_taylor_green", {"code": "pysph", "case_label": "taylor_green",
                                             "scheme": scheme, "nx": nx, "python": args.pysph,
                                             "end_time": m["tg_end_time"],
                                             "threads": args.threads, "kernel": "pysph default",
                                             "precision": "float64"}


def _tg_base(args):
    scheme = BASE_SCHEME["taylor_green_2d"]
    return scheme if scheme in args.schemes else args.schemes[0]


def _cuda_skip():
    """The CUDA backend runs only where numba sees a GPU; elsewhere the row says so."""
    try:
        from numba import cuda

        available = cuda.is_available()
    except Exception:  # noqa: BLE001 - any failure to find a GPU means: no GPU
        available = False
    return {} if available else {"skip": "skipped: no CUDA GPU on this machine"}


def _analysis(m, args):
    t = args.threads
    for dim in (2, 3):
        default_nb = {2: 24, 3: 55}[dim]
        for ratio in m["vgt_rc_over_dx"][dim]:
            for method in ("sph", "corrected"):
                for eps in m["vgt_eps_A"]:
                    yield "vgt", _base(dim=dim, rc_over_dx=ratio, arrangement="disordered",
                                       vgt_method=method, eps_A=eps, neighbours=default_nb,
                                       threads=t, case_label=f"vgt_{dim}d")
        for nb in m["vgt_neighbours"][dim]:
            if nb != default_nb:
                yield "vgt", _base(dim=dim, rc_over_dx=m["vgt_rc_over_dx"][dim][-1],
                                   arrangement="disordered", vgt_method="corrected",
                                   eps_A=0.0, neighbours=nb, threads=t,
                                   case_label=f"vgt_{dim}d")
    for nx in m["ftle_nx"]:
        for arrangement in ("grid", "jittered"):
            for k in m["ftle_neighbours"]:
                for dt in m["ftle_dt"]:
                    yield "ftle", _base(nx=nx, arrangement=arrangement, neighbours=k,
                                        ftle_dt=dt, threads=t)


def _test_case_1(m, args):
    for spacing in m["tc1_spacing"]:
        yield "test_case_1", _base(spacing=spacing, scheme=BASE_SCHEME["test_case_1"],
                                   after=m["tc1_after"], vgt_method="corrected", eps_A=0.0,
                                   bins=40, threads=args.threads)


def _throughput(m, args):
    if not args.pysph:
        return
    common = {"steps": m["throughput_steps"], "threads": args.threads, "python": args.pysph,
              "precision": "float64", "case_label": "dam_break_3d_throughput"}
    yield "dam_break_3d_throughput", {"code": "pysph", **common}
    yield "dam_break_3d_throughput", _base(neighbours=80, fluid_particles="pysph",
                                           scheme=BASE_SCHEME["dam_break_3d"], **common)


def make_plan(args):
    """``[(case, settings), ...]`` in run order (cheap analysis first, PySPH beside ours)."""
    m = QUICK if args.quick else FULL
    plan = list(_analysis(m, args))
    plan += list(_taylor_green(m, args))
    plan += list(_solver_case("dam_break", "dam_break_2d", "a_over_dx", m["db_a_over_dx"],
                              m["db_knob_a_over_dx"], {}, m, args.schemes, args.threads))
    plan += list(_solver_case("still_water", "still_water_2d", "depth_over_dx",
                              m["sw_depth_over_dx"], m["sw_depth_over_dx"][:1],
                              {"end_time": m["sw_end_time"]}, m, args.schemes,
                              args.threads))
    plan += list(_test_case_1(m, args))
    plan += list(_throughput(m, args))
    if args.cases:
        plan = [(c, s) for c, s in plan
                if c in args.cases or s.get("case_label") in args.cases]
    return plan
