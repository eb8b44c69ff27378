site_name: sb3_pilco + heli_gym
site_description: PILCO as a Stable-Baselines3 algorithm, and the RL-Competition helicopter as a Gymnasium env
docs_dir: .
site_dir: ../site
exclude_docs: |
  _scripts/
  mkdocs.yml
nav:
  - Home and quickstart: index.md
  - Environment: envs/heli_competition.md
  - PILCO user guide: modules/pilco.md
  - Results: results.md
  - Other tasks (cart-pole, classic control): other_envs.md
  - Reliability (numerical failures, memory): reliability.md
  - Gridworld: gridworld.md
  - Developer contracts: dev/contracts.md
  - Architecture (developer): dev/architecture.md
  - Changelog: misc/changelog.md
