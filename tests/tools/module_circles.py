#!/usr/bin/env python3
"""The module import graph of a Rust crate's src/ and its circles.

A module (a file) depends on another when it names a path in it
(`crate::a::b::Item`, `super::x::Item`, grouped `use` lists included); a
path through a parent's `pub use` counts as naming the file that defines
the item. Prints each strongly connected component of more than one module
(with `-v`, the edges inside it) and `circles: N`; exits 1 when N > 0.
Test modules (`#[cfg(test)] mod tests`) do not count.

    python3 tests/tools/module_circles.py src [-v]
"""
import os, re, sys
root = sys.argv[1] if len(sys.argv) > 1 else 'src'
mods = {}  # module path tuple -> file
for d, _, fs in os.walk(root):
    for f in fs:
        if not f.endswith('.rs'): continue
        p = os.path.relpath(os.path.join(d, f), root)[:-3].split(os.sep)
        if p[-1] == 'mod': p = p[:-1]
        if p in (['lib'], ['main']): p = []
        mods[tuple(p)] = os.path.join(d, f)
def resolve(path):
    # longest prefix that is a module
    for n in range(len(path), 0, -1):
        if tuple(path[:n]) in mods: return tuple(path[:n])
    return None
reexp = {}
for m, f in mods.items():
    src = open(f).read()
    for mm in re.finditer(r'pub(?:\([a-z]+\))? use (?:self::)?([a-z_][a-z0-9_]*)::(\{[^;]*\}|[A-Za-z_][A-Za-z0-9_]*)(?: as ([A-Za-z_0-9]+))?;', src, re.S):
        child = m + (mm.group(1),)
        if child not in mods: continue
        names = mm.group(2).strip('{}')
        for n in names.split(','):
            n = n.strip()
            if not n: continue
            if ' as ' in n: n = n.split(' as ')[1].strip()
            n = n.split('::')[-1]
            reexp.setdefault(m, {})[n] = child
def resolve_re(path):
    t = resolve(path)
    seen = 0
    while t is not None and seen < 10:
        seen += 1
        rest = path[len(t):]
        if rest and t in reexp and rest[0] in reexp[t]:
            t2 = reexp[t][rest[0]]
            path = list(t2) + list(rest)
            t = t2
            continue
        break
    return t
pat = re.compile(r'\b(crate|super|self)((?:::[A-Za-z_][A-Za-z0-9_]*)+|::\{)')
edges = {m: set() for m in mods}
for m, f in mods.items():
    src = open(f).read()
    # strip #[cfg(test)] mod tests { ... } roughly: cut from '#[cfg(test)]\nmod tests' to end
    i = src.find('#[cfg(test)]\nmod tests')
    if i >= 0: src = src[:i]
    src = re.sub(r'//[^\n]*', '', src)
    # expand use groups: crate::a::{b, c::d}
    for mm in re.finditer(r'\b(crate|super|self)((?:::[A-Za-z_][A-Za-z0-9_]*)*)::\{([^;]*?)\};', src, re.S):
        base = mm.group(1) + mm.group(2)
        for part in re.split(r',', mm.group(3)):
            part = part.strip().split(' as ')[0].strip()
            part = re.sub(r'::\{.*', '', part)
            if part: src += '\n' + base + '::' + part + ';'
    for mm in pat.finditer(src):
        head, rest = mm.group(1), mm.group(2)
        segs = [s for s in rest.split('::') if s and s != '{']
        is_modfile = f.endswith('mod.rs') or f.endswith('lib.rs')
        if head == 'crate': base = []
        elif head == 'self': base = list(m)
        else:
            base = list(m[:-1])
            while segs and segs[0] == 'super': segs = segs[1:]; base = base[:-1]
        t = resolve_re(base + segs)
        if t is not None and t != m: edges[m].add(t)
# Ignore edges from a parent mod file to its children (declarations) and child->parent re-export reading? keep all but parent->child via 'mod x;'
# Tarjan
idx = {}; low = {}; st = []; on = set(); comps = []; c = [0]
sys.setrecursionlimit(10000)
def sc(v):
    idx[v] = low[v] = c[0]; c[0] += 1; st.append(v); on.add(v)
    for w in edges[v]:
        if w not in idx: sc(w); low[v] = min(low[v], low[w])
        elif w in on: low[v] = min(low[v], idx[w])
    if low[v] == idx[v]:
        comp = []
        while True:
            w = st.pop(); on.discard(w); comp.append(w)
            if w == v: break
        comps.append(comp)
for v in mods:
    if v not in idx: sc(v)
big = [sorted('::'.join(x) or 'crate' for x in comp) for comp in comps if len(comp) > 1]
for comp in sorted(big, key=len, reverse=True):
    print(len(comp), ' '.join(comp))
print('circles:', len(big))
if '-v' in sys.argv:
    for comp in comps:
        if len(comp) < 2: continue
        cs = set(comp)
        print('--', len(comp))
        for v in sorted(comp):
            print('  ', '::'.join(v), '->', ', '.join(sorted('::'.join(w) for w in edges[v] if w in cs)))

sys.exit(1 if big else 0)
