#!/usr/bin/env bash
# Keeps one core for the real-time loop: moves every task that may move, and every interrupt that
# may move, to the other cores (what `cset shield` or `isolcpus` do); `off` gives each its CPU list
# back. Tasks started while the shield is on inherit the other cores. Needs root; without it
# nothing changes and the script says so.
#
#   scripts/shield_core.sh on [CORE]    # default core 0 (the INS core of `orthonav bench-loop`)
#   scripts/shield_core.sh off
#   scripts/shield_core.sh status [CORE]
set -uo pipefail
action=${1:-status}
core=${2:-0}
ncpu=$(nproc --all)
all="0-$((ncpu - 1))"
others=$(seq 0 $((ncpu - 1)) | grep -vx "$core" | paste -sd, -)
if [[ -z "$others" ]]; then
    echo "shield: one core only, nothing to shield" >&2
    exit 1
fi

state=${SHIELD_STATE:-/run/orthonav-shield}

# Moves every task that may move to CPUs $1, saving each one's CPU list first.
shield_tasks() {
    local moved=0 fixed=0
    : >"$state.tasks"
    for t in /proc/[0-9]*/task/[0-9]*; do
        tid=${t##*/}
        list=$(taskset -pc "$tid" 2>/dev/null | awk '{print $NF}') || continue
        if taskset -pc "$1" "$tid" >/dev/null 2>&1; then
            echo "$tid $list" >>"$state.tasks"
            moved=$((moved + 1))
        else
            fixed=$((fixed + 1))
        fi
    done
    echo "shield: $moved tasks moved to CPUs $1 ($fixed could not move: per-CPU kernel threads)"
}

shield_irqs() {
    local moved=0
    : >"$state.irqs"
    for f in /proc/irq/[0-9]*/smp_affinity_list; do
        old=$(cat "$f" 2>/dev/null) || continue
        if echo "$1" >"$f" 2>/dev/null; then
            echo "$f $old" >>"$state.irqs"
            moved=$((moved + 1))
        fi
    done
    echo "shield: $moved interrupts moved to CPUs $1"
}

# Gives every task and interrupt moved by `on` its CPU list back (tasks gone since are skipped).
restore() {
    local n=0
    if [[ -f "$state.tasks" ]]; then
        while read -r tid list; do
            taskset -pc "$list" "$tid" >/dev/null 2>&1 && n=$((n + 1))
        done <"$state.tasks"
        rm -f "$state.tasks"
    fi
    if [[ -f "$state.irqs" ]]; then
        while read -r f list; do echo "$list" >"$f" 2>/dev/null; done <"$state.irqs"
        rm -f "$state.irqs"
    fi
    echo "shield: $n tasks given their CPU lists back"
}

case "$action" in
on)
    if [[ $EUID -ne 0 ]]; then
        echo "shield: needs root; nothing changed" >&2
        exit 1
    fi
    if [[ -f "$state.tasks" ]]; then
        echo "shield: already on (see $state.tasks); run 'off' first" >&2
        exit 1
    fi
    shield_tasks "$others"
    shield_irqs "$others"
    echo "shield: CPU $core keeps only its per-CPU kernel threads; processes started now inherit CPUs $others"
    echo "shield: start the bench with 'taskset -c $all …' so that it may pin its threads to CPU $core"
    ;;
off)
    restore
    ;;
status)
    echo "tasks allowed on CPU $core:"
    for t in /proc/[0-9]*/task/[0-9]*; do
        list=$(taskset -pc "${t##*/}" 2>/dev/null | awk '{print $NF}')
        [[ -z "$list" ]] && continue
        if python3 -c "import sys; c=int(sys.argv[2]); s=set();
for p in sys.argv[1].split(','):
    a,_,b=p.partition('-'); s.update(range(int(a), int(b or a)+1))
sys.exit(0 if c in s else 1)" "$list" "$core"; then
            echo "  ${t##*/} $(cat "$t/comm" 2>/dev/null) ($list)"
        fi
    done | head -50
    ;;
*)
    echo "usage: $0 on|off|status [CORE]" >&2
    exit 2
    ;;
esac
