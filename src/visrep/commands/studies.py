"""The study items ``visrep reproduce`` knows (docs/methods/report.md, "reproduce"): per item a description,
the report flags, and per scale either one sweep (``presets``, ``seeds``, ``overrides``) or a list of
``stages`` (``stage(...)`` below), whose overrides may name an earlier stage's output as ``{stage}``.
"""

from __future__ import annotations

KINDS = ("expert", "collect", "pretrain", "sweep")

_CURL_TASKS = ("cartpole_swingup", "reacher_easy", "walker_walk", "cheetah_run", "finger_spin", "ball_in_cup_catch")
_VIZDOOM = ("dqn", "dqn-conv4", "drq", "aic-dqn", "deepmdp", "curl", "svea")
_SSL = ("byol", "simclr", "vicreg")
_AIC_FIG6 = ("aic", "aic-no-trans", "sac-aux", "deepmdp", "dbc")
# aic/mechanism-cartpole's arms A-E of issue 29 (heavy first, so an interrupted sweep has whole arms to
# compare), then F, a control the study does not run: SAC on the same ResNet-18 frozen at initialisation
_MECHANISM_ARMS = ("sac-resnet18", "aic-resnet18", "aic-no-trans-resnet18", "sac", "initial-resnet18",
                   "sac-random-resnet18")
_AIC_FIG8 = ("sac", "sac-aux", "aic")
_CARRACING_PRETRAIN = ("vae", "vae-frameskip", "infomax", "infomax-action")


def stage(name: str, kind: str, presets: list[str], overrides: tuple[str, ...] | list[str] = (),
          seeds: str = "1") -> dict:
    """One stage: ``kind`` (``expert`` | ``collect`` | ``pretrain``: one run per preset, in
    ``OUT/<name>/``; ``sweep``: presets x seeds x overrides into the sweep dir ``OUT/<name>/``).
    ``seeds`` is a sweep's; the other kinds run each preset at its own seed."""
    assert kind in KINDS, kind
    return {"name": name, "kind": kind, "presets": list(presets), "overrides": list(overrides), "seeds": seeds}


IMITATION_TASKS = ("cartpole_swingup", "walker_walk", "reacher_easy")  # the study's Table 1 columns


# The CPU-scale column at the study's control rate (issue 31): the quick presets at action repeat 1. Its
# expert takes 100k agent steps (the quick expert's 25k at action repeat 8 would leave a state SAC at one
# action per physics step far from its return) and records 10 episodes of 1,000 steps (10k frames, the
# pretraining set of the quick presets' 50 x 125 = 6.25k at a comparable size); everything downstream is
# the quick presets' own budget (5 pretraining epochs, 5k BC / 3k ABC steps, 5 evaluation episodes).
AR1_QUICK_EXPERT = ("env.action_repeat=1", "frames=100000", "eval_every_frames=10000",
                    "checkpoint_every_frames=25000", "expert.episodes=10")
# Tasks whose return is all or nothing per episode: the demos keep only episodes that succeed. reacher_easy's
# 100k-step expert evaluated at 968 yet recorded 3 of 10 episodes at 0-6 (docs/results.md, "Fig. 10 on
# reacher_easy"); the study's demos come from an expert at 937 +- 18, so a demo that never reaches the target is
# not one of its demonstrations. 500 sits between the two modes (a reached target scores ~960, a miss < 10).
AR1_MIN_RETURN = {"reacher_easy": 500}


def imitation_table1(quick: bool, tasks: tuple[str, ...] = IMITATION_TASKS, study_rate: bool = False) -> dict:
    """The visual-imitation study's Table 1, one column per task: expert demos, three SSL encoders on them,
    then kNN (4 actors) and BC on each encoder, and ABC (crop, translate) end to end; 3 seeds. Each task's
    stages are named ``<stage>-<task>`` and read only that task's expert and encoders. ``study_rate``
    (quick only; the paper presets already are): every stage at action repeat 1, the study's control rate,
    with the expert budget of ``AR1_QUICK_EXPERT``."""
    q = "-quick" if quick else ""
    # BC / ABC honour bf16 + channels_last, the setting their quick presets were run at (docs/results.md);
    # kNN trains nothing, and the state expert's compiled SAC update refuses precision=bf16
    fast = ["precision=auto", "channels_last=true"] if quick else []
    rate = ["env.action_repeat=1"] if quick and study_rate else []
    expert = list(AR1_QUICK_EXPERT) if quick and study_rate else []
    stages, report = [], []
    for name in tasks:
        task, t = f"imitation/{name}", f"-{name}"
        demos = f"imitate.dataset={{expert{t}}}"
        keep = ([f"expert.min_return={AR1_MIN_RETURN[name]}"] if quick and study_rate and name in AR1_MIN_RETURN
                else [])
        stages += [
            stage(f"expert{t}", "expert", [f"{task}-expert{q}"], [*expert, *keep]),
            stage(f"pretrain{t}", "pretrain", [f"imitation/pretrain-{o}-{name}{q}" for o in _SSL],
                  [f"pretrain.dataset={{expert{t}}}"]),
            stage(f"knn{t}", "sweep", [f"{task}-knn{q}"], [demos, f"encoder.checkpoint={{pretrain{t}}}",
                                                          "agent.metric=l1,l2", "agent.weighting=soft,hard", *rate],
                  seeds="1-3"),
            stage(f"bc{t}", "sweep", [f"{task}-bc{q}"], [demos, f"encoder.checkpoint={{pretrain{t}}}", *fast, *rate],
                  seeds="1-3"),
            stage(f"abc{t}", "sweep", [f"{task}-abc-crop{q}", f"{task}-abc-translate{q}"], [demos, *fast, *rate],
                  seeds="1-3"),
        ]
        report += [f"pretrain{t}", f"knn{t}", f"bc{t}", f"abc{t}"]
    return {"stages": stages, "report_from": report}


def carracing_table(quick: bool) -> dict:
    """The decoupling study's CarRacing table: random-policy frames, four pretrained encoders on them, then
    PPO on raw pixels, a random CNN and each frozen pretrained encoder."""
    q = "-quick" if quick else ""
    # the CPU-scale budget of carracing/ppo-raw-quick, in bf16 as the CPU runs of docs/results.md
    budget = (["frames=64000", "eval_every_frames=16000", "eval_episodes=2", "checkpoint_every_frames=0",
               "env.no_progress_steps=20", "agent.rollout_steps=1000", "precision=auto"] if quick else [])
    seeds = "1-2" if quick else "1-6"
    stages = [stage("collect", "collect", ["carracing/collect-random"])]
    stages += [stage(f"pretrain-{o}", "pretrain", [f"carracing/pretrain-{o}{q}"],
                     ["pretrain.dataset={collect}", *(["precision=auto"] if quick else [])])
               for o in _CARRACING_PRETRAIN]
    stages.append(stage("ppo", "sweep", ["carracing/ppo-raw", "carracing/ppo-random-cnn"], budget, seeds))
    stages += [stage(f"ppo-{o}", "sweep", [f"carracing/ppo-{o}"], [f"encoder.checkpoint={{pretrain-{o}}}", *budget],
                     seeds) for o in _CARRACING_PRETRAIN]
    return {"stages": stages, "report": ["--best-agent", "5" if quick else "100"],
            "report_from": ["ppo", *(f"ppo-{o}" for o in _CARRACING_PRETRAIN)]}


def carracing_table_tuned(quick: bool) -> dict:
    """The decoupling study's Tables 1-2 and Fig. 5 as it ran them (Sec. 5.2, the tuned setting: buffer
    2000, frame skip 6): a Raw-Pixel PPO run whose checkpoints give the pretraining frames (Sec. 3: frames
    "extracted during the training of a single PPO agent from the RawPixel baseline"), the four encoders
    pretrained on them (stacks spaced by that run's frame skip), then PPO on raw pixels, a random CNN and
    each frozen encoder over the seeds. Quick: the CPU budget of ``carracing_table`` and 3-epoch pretraining
    (the ``-quick`` pretrain presets' scale) on the tuned presets."""
    budget = (["frames=64000", "eval_every_frames=16000", "eval_episodes=2", "checkpoint_every_frames=0",
               "env.no_progress_steps=20", "precision=auto"] if quick else [])
    # the collection run keeps ten checkpoints spread over its budget ("1000 frames out of every 300 episodes")
    spread = ["keep_checkpoints=10", f"checkpoint_every_frames={6400 if quick else 400000}"]
    seeds = "1-2" if quick else "1-6"
    stages = [stage("ppo-collect", "sweep", ["carracing/ppo-raw-tuned"],
                    [*[b for b in budget if not b.startswith("checkpoint_every")], *spread], "1"),
              stage("collect", "collect", ["carracing/collect-ppo-tuned"], ["collect.policy={ppo-collect}/seed1"])]
    stages += [stage(f"pretrain-{o}", "pretrain", [f"carracing/pretrain-{o}-tuned"],
                     ["pretrain.dataset={collect}", *(["precision=auto", "pretrain.epochs=3"] if quick else [])])
               for o in _CARRACING_PRETRAIN]
    stages.append(stage("ppo", "sweep", ["carracing/ppo-raw-tuned", "carracing/ppo-random-cnn-tuned"], budget, seeds))
    stages += [stage(f"ppo-{o}", "sweep", [f"carracing/ppo-{o}-tuned"], [f"encoder.checkpoint={{pretrain-{o}}}",
                                                                         *budget], seeds)
               for o in _CARRACING_PRETRAIN]
    return {"stages": stages, "report": ["--best-agent", "5" if quick else "100"],
            "report_from": ["ppo", *(f"ppo-{o}" for o in _CARRACING_PRETRAIN)]}


TRANSFER_METHODS = ("state-sac", "sacae", "svea")  # the report's three agents: SAC from states, SAC+AE, SVEA


def transfer_grid(domain: str, method: str, quick: bool) -> dict:
    """One grid of the task-adaptation report: ``method`` on ``domain`` stand / walk / run from scratch,
    then walk and run initialised from stand, and run from walk (``init_from`` of the same seed)."""
    q = "-quick" if quick else ""
    seeds = "1-3" if quick else "1-5"
    pre = f"transfer/{domain}"

    def scratch(task: str) -> dict:
        return stage(task, "sweep", [f"{pre}_{task}-{method}{q}"], seeds=seeds)

    def adapted(task: str, source: str) -> dict:  # {seed} is init_from's own: the trial's seed
        return stage(f"{task}-from-{source}", "sweep", [f"{pre}_{task}-{method}-from-{source}{q}"],
                     [f"init_from={{{source}}}/seed{{seed}}"], seeds)

    return {"stages": [scratch("stand"), scratch("walk"), scratch("run"), adapted("walk", "stand"),
                       adapted("run", "stand"), adapted("run", "walk")]}


def walker_drq_divergence(quick: bool) -> dict:
    """Issue 12's ablations of the diverging DrQ run on walker_walk (docs/methods/sac.md, "Divergence
    audit"): the recorded command from scratch, then one change at a time, every run with the
    instruments on (``agent.diagnostics``); 100k frames each (the divergence began at ~30k)."""
    base = ["frames=100000", "agent.batch_size=128", "agent.k_target=1", "agent.m_q=1", "precision=auto",
            "channels_last=true", "env.render=fast", "agent.diagnostics=true", "checkpoint_every_frames=10000"]
    seeds = "1" if quick else "1-3"
    changes = {
        "encoder-tau": ["agent.encoder_tau=0.01"],  # DrQ's one tau for the whole critic, encoder included
        "k2": ["agent.k_target=2"],
        "k2-m2": ["agent.k_target=2", "agent.m_q=2"],
        "batch256": ["agent.batch_size=256"],
        "alpha-beta1": ["agent.alpha_beta1=0.9"],
        "render-standard": ["env.render=standard"],
        "lr": ["agent.critic_lr=5e-4", "agent.actor_lr=5e-4"],
        "cadence": ["agent.actor_update_every=1", "agent.critic_target_update_every=1", "agent.critic_tau=0.005",
                    "agent.encoder_tau=0.025"],
    }

    def changed(extra: list[str]) -> list[str]:
        keys = {item.split("=")[0] for item in extra}
        return [item for item in base if item.split("=")[0] not in keys] + extra

    def named(name: str, items: list[str]) -> list[str]:  # one experiment per stage in the report
        return [f"run_name=walker-drq-{name}", *items]

    stages = [stage("baseline", "sweep", ["dmc/walker_walk-drq"], named("baseline", base), seeds)]
    stages += [stage(name, "sweep", ["dmc/walker_walk-drq"], named(name, changed(extra)), seeds)
               for name, extra in changes.items()]
    stages.append(stage("drq-paper", "sweep", ["dmc/walker_walk-drq-paper"], named("drq-paper", ["frames=100000"]),
                        seeds))
    return {"stages": stages, "report_from": [st["name"] for st in stages]}


# item -> description, report flags, and per scale: presets, seeds, overrides (one sweep) or stages
STUDIES: dict[str, dict] = {
    "debug/augment": {
        "about": "SAC with vs without the DrQ shift on the fake env (the recorded tiny sweep)",
        "report": ["--stats"],
        "quick": {"presets": ["debug"], "seeds": "1-3", "overrides": ["agent.augment=shift,none"]},
        "paper": {"presets": ["debug"], "seeds": "1-10", "overrides": ["agent.augment=shift,none", "frames=20000"]},
    },
    "dmc/walker-drq-divergence": {
        "about": "issue 12's ablations of the DrQ critic that diverged on walker_walk (batch 128, K = M = 1, bf16, "
                 "fast render): the recorded setting, then encoder tau, K, K and M, batch, temperature betas, "
                 "render, learning rates, cadence one at a time, and DrQ's own setting; 100k frames each, the "
                 "divergence instruments on (quick: 1 seed; paper: 3 seeds; 50k updates per run, ~4 h of both cores at "
                 "the 3.3 updates/s measured on CPU: a GPU job)",
        "report": ["--stats", "--divergence"],
        "quick": walker_drq_divergence(quick=True),
        "paper": walker_drq_divergence(quick=False),
    },
    "dmc/curl-table1": {
        "about": "pixel SAC vs DrQ on the six DMC tasks of CURL Table 1, normalised by scales.yaml",
        "report": ["--stats"],
        "quick": {"presets": [f"dmc/{t}-{m}" for t in ("cartpole_swingup", "walker_walk") for m in ("sac", "drq")],
                  "seeds": "1-3", "overrides": ["frames=20000", "eval_every_frames=5000", "env.render=fast"]},
        "paper": {"presets": [f"dmc/{t}-{m}" for t in _CURL_TASKS for m in ("sac", "drq")], "seeds": "1-10",
                  "overrides": []},
    },
    "vizdoom/table1": {
        "about": "AIC study Table 1 on the VizDoom medikit task: DQN (ResNet-18 and Conv-4), DrQ, CURL, SVEA, "
                 "DeepMDP and AIC on DQN; return and survival time over the final evaluation's episodes",
        "report": ["--stats", "--vizdoom-table"],
        # quick: ResNet-18 at quarter width (the presets), 40k frames, 10 episodes per evaluation
        "quick": {"presets": [f"vizdoom/medikit-{m}-quick" for m in _VIZDOOM], "seeds": "1-2",
                  "overrides": ["eval_episodes=10"]},
        "paper": {"presets": [f"vizdoom/medikit-{m}" for m in _VIZDOOM], "seeds": "1-5", "overrides": []},
    },
    # the AIC study's figures on the driving task that runs here (highway-env; its CARLA runs need a
    # server: aic/carla-aic) and, for the baselines without a highway preset, on DMC cartpole_swingup
    "aic/fig6": {
        "about": "AIC study Fig. 6 (ablations and representation baselines) on cartpole_swingup from pixels: AIC, "
                 "AIC w/o L_trans, SAC + auxiliary, DeepMDP, DBC",
        "report": ["--stats"],
        "quick": {"presets": [f"aic/cartpole_swingup-{m}-quick" for m in _AIC_FIG6], "seeds": "1-3",
                  "overrides": []},
        # no paper-scale cartpole AIC presets: the quick ones at the baselines' paper budget (500k frames)
        "paper": {"presets": [f"aic/cartpole_swingup-{m}-quick" for m in _AIC_FIG6], "seeds": "1-5",
                  "overrides": ["frames=500000", "eval_every_frames=10000"]},
    },
    "aic/mechanism-cartpole": {
        "about": "AIC's mechanism at CPU scale (issue 29): on cartpole_swingup from pixels, does AIC with the paper's "
                 "defaults recover what the heavy encoder costs SAC? SAC quarter-width ResNet-18 (expected to "
                 "degrade), AIC with the same ResNet-18, AIC w/o L_trans, AIC with initial decoupling only, and SAC "
                 "Conv-4 as the light reference, and SAC on the ResNet-18 frozen at initialisation as a control; "
                 "IQM with 95 % CIs, P(AIC > SAC), the oscillation indicator and the weight-space path of each "
                 "run's encoder",
        "report": ["--stats", "--oscillation", "--trajectory"],
        # precision: fp32 + channels_last, the fastest path on an AVX2-only CPU, where bf16 runs 5-70x slower
        # (docs/results.md); the heavy arms first, so an interrupted sweep has complete arms to compare
        "quick": {"presets": [f"aic/cartpole_swingup-{m}-quick" for m in _MECHANISM_ARMS],
                  "seeds": "1-5",
                  "overrides": ["frames=30000", "precision=fp32", "channels_last=true",
                                "trajectory_every_frames=2500", "torch_threads=1"],
                  # the arms still rising at 30k go on to 60k (issue 29): `reproduce ... --extend 60000` resumes
                  # finished trials, which needs their replay (a sweep drops it by default)
                  "keep_replay": True},
        "paper": {"presets": [f"aic/cartpole_swingup-{m}-quick" for m in _MECHANISM_ARMS],
                  "seeds": "1-5",
                  "overrides": ["frames=500000", "eval_every_frames=10000", "trajectory_every_frames=10000"]},
    },
    "aic/heavy-cartpole": {
        "about": "AIC study's heavy-encoder comparison (Figs. 1b / 8) on cartpole_swingup from pixels: AIC vs SAC vs "
                 "SAC + auxiliary, each with Conv-4 and ResNet-18, the oscillation indicator of the trained "
                 "encoder's last conv and its weight trajectory recorded (report: --oscillation --trajectory)",
        "report": ["--stats", "--oscillation", "--trajectory"],
        # quick: ResNet-18 at quarter width (the presets), 30k frames, bf16 + channels_last (docs/results.md)
        "quick": {"presets": [f"aic/cartpole_swingup-{m}{e}-quick" for m in ("aic", "sac", "sac-aux")
                              for e in ("", "-resnet18")], "seeds": "1-2",
                  "overrides": ["frames=30000", "precision=auto", "channels_last=true",
                                "trajectory_every_frames=2500"]},
        "paper": {"presets": [f"aic/cartpole_swingup-{m}{e}-quick" for m in ("aic", "sac", "sac-aux")
                              for e in ("", "-resnet18")], "seeds": "1-5",
                  "overrides": ["frames=500000", "eval_every_frames=10000", "trajectory_every_frames=10000"]},
    },
    "aic/fig7": {
        "about": "AIC study Fig. 7 (decoupling strategies) on highway-env: greedy bootstrapping (AIC) vs stepping "
                 "decoupling vs initial decoupling, Conv-4",
        "report": ["--stats"],
        "quick": {"presets": [f"aic/highway-{m}-quick" for m in ("aic", "stepping", "initial")], "seeds": "1-3",
                  "overrides": []},
        "paper": {"presets": [f"aic/highway-{m}" for m in ("aic", "stepping", "initial")], "seeds": "1-5",
                  "overrides": []},
    },
    "aic/fig8": {
        "about": "AIC study Fig. 8 (heavy encoders) on highway-env: SAC vs SAC + auxiliary vs AIC, each with Conv-4, "
                 "VGG-11, ResNet-18 and ResNet-34 (quick: Conv-4 and quarter-width ResNet-18), the oscillation "
                 "indicator recorded",
        "report": ["--stats", "--oscillation"],
        "quick": {"presets": [f"aic/highway-{m}{e}-quick" for m in _AIC_FIG8 for e in ("", "-resnet18")],
                  "seeds": "1-3", "overrides": []},
        "paper": {"presets": [f"aic/highway-{m}{e}" for m in _AIC_FIG8
                              for e in ("", "-vgg11", "-resnet18", "-resnet34")],
                  "seeds": "1-5", "overrides": []},
    },
    "imitation/table1": {
        "about": "visual-imitation study Table 1, all three tasks (cartpole_swingup, walker_walk, reacher_easy): "
                 "expert, BYOL / SimCLR / VICReg pretraining, kNN and BC on each encoder, ABC crop / translate",
        "report": ["--imitation-table"],
        "quick": imitation_table1(quick=True),
        "paper": imitation_table1(quick=False),
    },
    **{f"imitation/table1-{name}": {
        "about": f"visual-imitation study Table 1, the {name} column alone",
        "report": ["--imitation-table"],
        "quick": imitation_table1(quick=True, tasks=(name,)),
        "paper": imitation_table1(quick=False, tasks=(name,)),
    } for name in IMITATION_TASKS},
    **{f"imitation/table1-{name}-ar1": {
        "about": f"visual-imitation study Table 1, the {name} column at the study's control rate (action repeat "
                 "1) at CPU scale: a 100k-step state expert, 10 demos of 1,000 steps, the quick presets downstream",
        "report": ["--imitation-table"],
        "quick": imitation_table1(quick=True, tasks=(name,), study_rate=True),
        "paper": imitation_table1(quick=False, tasks=(name,)),
    } for name in IMITATION_TASKS},
    "carracing/table": {
        "about": "decoupling study's CarRacing table: random-policy frames, VAE / VAE-Frameskip / InfoMax / "
                 "InfoMax-Action pretraining, PPO on raw pixels, a random CNN and each frozen encoder",
        "report": ["--best-agent", "100"],
        "quick": carracing_table(quick=True),
        "paper": carracing_table(quick=False),
    },
    "carracing/table-tuned": {
        "about": "decoupling study's Tables 1-2 / Fig. 5 at its tuned setting (buffer 2000, frame skip 6): a "
                 "Raw-Pixel PPO run, frames collected along it, the four encoders pretrained on them, then PPO "
                 "on raw pixels, a random CNN and each frozen encoder",
        "report": ["--best-agent", "100"],
        "quick": carracing_table_tuned(quick=True),
        "paper": carracing_table_tuned(quick=False),
    },
    **{f"transfer/{domain}-{method}": {
        "about": f"task-adaptation study, {domain} with {method}: stand / walk / run from scratch, walk and run "
                 "from stand, run from walk (init_from the same seed); one axes per task (grid.png)",
        "report": ["--stats", "--grid"],
        "quick": transfer_grid(domain, method, quick=True),
        "paper": transfer_grid(domain, method, quick=False),
    } for domain in ("walker", "humanoid") for method in TRANSFER_METHODS},
}
