"""The `algorithms` study: the paper's first claim, bang-bang within each algorithm."""
from __future__ import annotations

from bangbang_acme.studies import base, learning_curves, protocol


class Algorithms(learning_curves._CurveStudy):
  """The paper's first claim across algorithms: PPO, SAC and MPO, each with a Gaussian and a
  bang-bang head, one panel per task, one line per algorithm and head (colour and marker per
  head, line style per algorithm). MPO's runs are the `heads` study's (the same run
  directories). Budgets per algorithm: SAC and MPO the protocol's per task; PPO, on-policy,
  `PPO_BUDGET_FACTOR` times it (each env step is used for one batch of epochs only, where the
  off-policy learners replay it: PPO's usual dm_control budgets are several times theirs).
  PPO's networks and update scheme are the paper's PPO library's (Tonic: 64-64, 80 full-batch
  iterations of 4096 transitions, KL early stop at 0.015, λ 0.97; `AGENT_OVERRIDES`)."""
  name = "algorithms"
  doc = "PPO, SAC and MPO per policy head: evaluation return (greedy), mean ± std over seeds"
  tasks = ("cartpole:swingup", "finger:spin", "walker:walk")
  head_defaults = ("gaussian", "bang_bang")
  AGENTS = ("ppo", "sac", "mpo")
  AGENT_LABELS = {"ppo": "PPO", "sac": "SAC", "mpo": "MPO"}
  AGENT_LINES = {"ppo": ":", "sac": "--", "mpo": "-"}
  PPO_BUDGET_FACTOR = 5
  # Each agent's settings besides its name: PPO's are the paper's PPO library's
  # (configs/ppo.toml, which tests/test_study_mechanics.py keeps equal to these).
  AGENT_OVERRIDES = {
      "ppo": ("agent=ppo", "network.policy_layer_sizes=[64,64]",
              "network.critic_layer_sizes=[64,64]", "ppo.batch_size=64",
              "ppo.num_minibatches=1", "ppo.num_epochs=80", "ppo.gae_lambda=0.97",
              "ppo.kl_threshold=0.015"),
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
    """One panel per task: {(agent, head): [specs]}."""
    panels = {}
    for spec, _ in specs:
      panels.setdefault(spec.task, {}).setdefault(
          (self.agent_of(spec.variant), spec.head), []).append(spec)
    return list(panels.items())

  def draw(self, out_dir):
    specs, manifest = base.read_manifest(out_dir)
    plt = base.pyplot()
    panels = self.panels(specs)
    figure, axes = plt.subplots(1, len(panels), figsize=(4.8 * len(panels), 3.8),
                                squeeze=False)
    rows, results = [], {}
    for ax, (task, groups) in zip(axes.flat, panels):
      for (agent, head), group in sorted(groups.items(), key=lambda kv: (
          self.AGENTS.index(kv[0][0]), kv[0][1])):
        directories = [base.data_dir(out_dir, s) for s in group]
        style = base.head_style(head)
        label = f"{self.AGENT_LABELS[agent]} {style['label']}"
        learning_curves.plot_curve(ax, directories, style, label, self.AGENT_LINES[agent],
                                   alpha=0.12, marks=8)
        entry = learning_curves.summary(directories)
        results[f"{task}/{agent}/{head}"] = {**entry, "seeds": [s.seed for s in group]}
        rows.append([task, self.AGENT_LABELS[agent], style["label"], len(entry["final"]),
                     base.mean_std(entry["final"]), base.mean_std(entry["best"]),
                     f"{min(entry['env_steps'], default=0):,}"])
      learning_curves.label_axes(ax, task)
    # The legend below the panels, never over a curve.
    handles, labels = axes.flat[0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="lower center", ncol=min(6, max(1, len(labels))),
                  fontsize=7, frameon=False)
    figure.suptitle(self.doc + (" (SMOKE)" if manifest.get("smoke") else ""))
    figure.tight_layout(rect=(0, 0.1, 1, 1))
    base.stamp_smoke(figure, manifest)
    table = base.markdown_table(
        ["task", "algorithm", "head", "seeds", "final return (last 10 % of evaluations)",
         "best evaluation", "env steps (fewest)"], rows)
    base.write_outputs(out_dir, self.name, {self.name: figure}, table, results,
                       base.manifest_line(manifest) + self.preamble(specs))

  def preamble(self, specs) -> str:
    budgets = sorted({(spec.task, self.agent_of(spec.variant), b) for spec, b in specs})
    return ("\nBudgets (env steps): " + "; ".join(
        f"{task} {self.AGENT_LABELS[agent]} {b:,}" for task, agent, b in budgets) + "\n")
