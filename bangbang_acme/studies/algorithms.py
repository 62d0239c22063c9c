"""The `algorithms` study: the paper's first claim, bang-bang within each algorithm."""
from __future__ import annotations

from bangbang_acme.studies import base, folder, learning_curves, protocol


class Algorithms(learning_curves._CurveStudy):
  """The paper's first claim across algorithms: PPO, SAC and MPO, each with a Gaussian and a
  bang-bang head, a panel per algorithm and task, one line per head (colour and marker per
  head). MPO's runs are the `heads` study's (the same run
  directories). Budgets per algorithm: SAC and MPO the protocol's per task; PPO, on-policy,
  `PPO_BUDGET_FACTOR` times it (each env step is used for one batch of epochs only, where the
  off-policy learners replay it: PPO's usual dm_control budgets are several times theirs).
  PPO's networks and update scheme are the paper's PPO library's (Tonic: 64-64, 80 full-batch
  iterations of 4096 transitions, KL early stop at 0.015, λ 0.97, an observation normaliser, a
  tanh-bounded Gaussian mean), its Gaussian starting at stddev 1 (`AGENT_OVERRIDES`)."""
  name = "algorithms"
  doc = "PPO, SAC and MPO per policy head: evaluation return (greedy), mean ± std over seeds"
  tasks = ("cartpole:swingup", "finger:spin", "walker:walk")
  head_defaults = ("gaussian", "bang_bang")
  AGENTS = ("ppo", "sac", "mpo")
  AGENT_LABELS = {"ppo": "PPO", "sac": "SAC", "mpo": "MPO"}
  PPO_BUDGET_FACTOR = 5
  # Each agent's settings besides its name: PPO's are the paper's PPO library's
  # (configs/ppo.toml, which tests/test_study_mechanics.py keeps equal to these).
  AGENT_OVERRIDES = {
      "ppo": ("agent=ppo", "network.policy_layer_sizes=[64,64]",
              "network.critic_layer_sizes=[64,64]", "ppo.batch_size=64",
              "ppo.num_minibatches=1", "ppo.num_epochs=80", "ppo.gae_lambda=0.97",
              "ppo.kl_threshold=0.015", "ppo.normalize_observations=true",
              "ppo.bounded_mean=true", "network.init_scale=1.0"),
      "sac": ("agent=sac",),
      "mpo": (),
  }

  def study_heads(self, options, task):
    return options.pick("heads", self.head_defaults)

  def study_seeds(self, options, task):
    return options.pick("seeds", (0,) if options.smoke else protocol.DEFAULT_SEEDS)

  def variants(self, task):
    return [(task, task, "base" if agent == "mpo" else agent, self.AGENT_OVERRIDES[agent])
            for agent in self.AGENTS]

  @classmethod
  def agent_of(cls, variant: str) -> str:
    return "mpo" if variant == "base" else variant

  def runs(self, options):
    specs = []
    for spec, run_budget in super().runs(options):
      agent = self.agent_of(spec.variant)
      if options.agents and agent not in options.agents:
        continue
      factor = self.PPO_BUDGET_FACTOR if agent == "ppo" and not (
          options.num_env_steps or options.smoke) else 1
      specs.append((spec, run_budget * factor))
    return specs

  def panels(self, specs) -> list:
    """[(agent, task, {head: [specs]})]: one panel per algorithm (row) and task (column), in
    the order of AGENTS and of the tasks' first runs."""
    tasks = list(dict.fromkeys(spec.task for spec, _ in specs))
    groups = {}
    for spec, _ in specs:
      groups.setdefault((self.agent_of(spec.variant), spec.task), {}).setdefault(
          spec.head, []).append(spec)
    return [(agent, task, groups[agent, task]) for agent in self.AGENTS for task in tasks
            if (agent, task) in groups]

  def draw(self, out_dir):
    """The paper's head-comparison layout: a row per algorithm, a column per task, a line per
    head, so that each row has its own budget on its x-axis (PPO's is several times the
    others') and the comparison the claim is about, the heads within one algorithm, shares a
    panel."""
    specs, manifest = folder.read_manifest(out_dir)
    plt = base.pyplot()
    panels = self.panels(specs)
    agents = list(dict.fromkeys(agent for agent, _, _ in panels))
    tasks = list(dict.fromkeys(task for _, task, _ in panels))
    figure, axes = plt.subplots(len(agents), len(tasks), squeeze=False, sharey=True,
                                figsize=(4.4 * len(tasks), 3.3 * len(agents)))
    used, rows, results = set(), [], {}
    for agent, task, groups in panels:
      ax = axes[agents.index(agent), tasks.index(task)]
      used.add(ax)
      directories = {h: [folder.data_dir(out_dir, s) for s in groups[h]]
                     for h in base.head_order(groups)}
      learning_curves.plot_curves(ax, directories, f"{self.AGENT_LABELS[agent]}: {task}")
      # Below the panel, never over a curve (each panel counts its own seeds).
      ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.24), ncol=2,
                frameon=False)
      for head, dirs in directories.items():
        entry = learning_curves.summary(dirs)
        results[f"{task}/{agent}/{head}"] = {**entry, "seeds": [s.seed for s in groups[head]]}
        rows.append([task, self.AGENT_LABELS[agent], base.head_style(head)["label"],
                     len(entry["final"]), base.mean_std(entry["final"]),
                     base.mean_std(entry["best"]), f"{min(entry['env_steps'], default=0):,}"])
    for ax in axes.flat:
      if ax not in used:
        ax.axis("off")
    figure.suptitle(self.doc + (" (SMOKE)" if manifest.get("smoke") else ""),
                    fontsize=10 if len(tasks) == 1 else 12)
    figure.tight_layout()
    folder.stamp_smoke(figure, manifest)
    rows.sort(key=lambda row: tasks.index(row[0]))
    table = base.markdown_table(
        ["task", "algorithm", "head", "seeds", "final return (last 10 % of evaluations)",
         "best evaluation", "env steps (fewest)"], rows)
    base.write_outputs(out_dir, self.name, {self.name: figure}, table, results,
                       folder.manifest_line(manifest, self.budgets(specs)))

  def budgets(self, specs) -> str:
    """Per task and algorithm (the manifest's per task would list one task twice)."""
    budgets = sorted({(spec.task, self.AGENTS.index(self.agent_of(spec.variant)), b)
                      for spec, b in specs})
    return ", ".join(f"{task} {self.AGENT_LABELS[self.AGENTS[a]]} {b:,}"
                     for task, a, b in budgets) + " env steps"
