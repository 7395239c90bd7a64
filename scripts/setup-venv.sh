#!/usr/bin/env bash
# Create the virtual environment and install uavfuse into it (editable, with its dev extras).
#
# The installer is uv (from PyPI, into the venv): it resolves and links in seconds where pip takes
# minutes. PyTorch goes in first, from the first of:
#   1. TORCH_INDEX, when set (a cluster picks the CUDA build that matches its driver);
#   2. a local wheel of TORCH_SPEC in pip's find-links folders (pip's config or PIP_FIND_LINKS),
#      which pip would have taken and uv does not look for by itself;
#   3. uv's --torch-backend=auto: the CUDA build where an NVIDIA driver is found, the CPU build
#      elsewhere.
# The package's own torch range is then already satisfied, so the second install adds no torch.
#
# Environment: VENV (default .venv), TORCH_SPEC (default torch==2.13.0), TORCH_INDEX (default none).
set -euo pipefail

venv=${VENV:-.venv}
torch_spec=${TORCH_SPEC:-torch==2.13.0}
torch_index=${TORCH_INDEX:-}

python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --quiet --disable-pip-version-check 'uv>=0.7.14,<1'
install=("$venv/bin/uv" pip install --quiet --compile-bytecode --python "$venv/bin/python")

# pip's find-links folders, from its config files and environment (space-separated lists).
find_links=()
for key in global.find-links install.find-links; do
    for dir in $("$venv/bin/pip" config get "$key" 2>/dev/null || true); do find_links+=("$dir"); done
done
for dir in ${PIP_FIND_LINKS:-}; do find_links+=("$dir"); done
mapfile -t find_links < <(printf '%s\n' "${find_links[@]}" | awk 'NF && !seen[$0]++')

# A local wheel of the requested release (any release for a spec without ==).
version=${torch_spec#*==}
[[ $version == "$torch_spec" ]] && version=""
local_dirs=() local_links=()
for dir in "${find_links[@]}"; do
    if compgen -G "$dir/torch-$version*.whl" > /dev/null; then
        local_dirs+=("$dir") local_links+=(--find-links "$dir")
    fi
done

if [[ -n $torch_index ]]; then
    echo "setup: $torch_spec from $torch_index"
    "${install[@]}" "$torch_spec" --index-url "$torch_index"
elif (( ${#local_links[@]} )); then
    echo "setup: $torch_spec from a local wheel (${local_dirs[*]})"
    "${install[@]}" "$torch_spec" "${local_links[@]}"
else
    echo "setup: $torch_spec for this machine's accelerator (uv --torch-backend=auto)"
    "${install[@]}" "$torch_spec" --torch-backend=auto
fi
echo "setup: uavfuse (editable) with its dev extras"
"${install[@]}" -e '.[dev]' "${local_links[@]}"
