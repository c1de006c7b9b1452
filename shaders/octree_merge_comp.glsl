#version 430
// octree_merge_comp.glsl -- the incremental update's edit scripts (octree.c, EDIT SCRIPTS):
// one invocation per edited leaf merges its old list (in the entry buffer at its old offset)
// with its removals and additions into its new list at its new offset, exactly as the CPU's
// merge_runs (octree.c) did, so that the GPU list equals the CPU tree's word for word.
//
// First each edit's place in the old list (binary search, before anything moves; kept in
// Places). Then the runs of the old list between edits move by the additions minus the
// removals before them: down (and, for a relocated list, all) front to back, up back to front,
// so that in place no run overwrites one that has yet to move; runs that stay are not touched.
// Then the additions are written into the gaps.
//
// Loops: llvmpipe ends a shader invocation's loops after 65535 iterations in all, counted for
// the lanes that run in lock step (a workgroup of 8 is one such group at 256 bits). So every
// loop moves one word or takes one edit per iteration (no nested word loops, whose lock-step
// count could add up over lanes), and a script edits lists of at most 12000 words with at most
// 768 edits (SCRIPT_MAX_WORDS, SCRIPT_MAX_EDITS): 768 x 15 + 2 x (12000 + 769) + 768 < 38000.
layout(local_size_x = 8) in;
layout(std430, binding = 0) readonly buffer Script { uint s[]; };
layout(std430, binding = 1) buffer Entries { uint e[]; };
layout(std430, binding = 2) buffer Places { uint P[]; };
uniform uint u_leaves;
uniform uint u_base;

const uint REMOVE = 0x80000000u;

void main()
{
    uint i = u_base + gl_GlobalInvocationID.x;
    if (i >= u_leaves)
        return;
    uint old_off = s[4u * i], new_off = s[4u * i + 1u], n = s[4u * i + 2u];
    uint eb = 4u * u_leaves + 1u;
    uint k0 = s[4u * i + 3u];
    uint ke = i + 1u < u_leaves ? s[4u * i + 7u] : s[4u * u_leaves];
    // (edit k is s[eb + k]; its place P[k]; removals k0 .. kr - 1, additions kr .. ke - 1)
    uint kr = k0;
    while (kr < ke && (s[eb + kr] & REMOVE) != 0u)
        kr++;
    // Places: a removal's is given; an addition's is found by binary search, one step per
    // iteration (the additions are ascending: each search starts where the last one ended).
    for (uint k = k0; k < kr; ++k)
        P[k] = s[eb + k] & ~REMOVE;
    uint k = kr, lo = 0u, hi = n;
    while (k < ke) {
        if (lo < hi) {
            uint mid = (lo + hi) / 2u;
            if (e[old_off + mid] < s[eb + k])
                lo = mid + 1u;
            else
                hi = mid;
            continue;
        }
        P[k] = lo;
        k++;
        hi = n;
    }
    bool reloc = old_off != new_off;
    // Runs that move down (relocated: all), front to back.
    uint x = k0, y = kr, cur = 0u;
    int sh = 0;
    uint px = x < kr ? P[x] : n, py = y < ke ? P[y] : n;
    for (;;) {
        bool add_first = y < ke && (x >= kr || py <= px);
        uint end = add_first ? py : px;
        if (cur < end && (reloc || sh < 0)) {
            // up to 4 words an iteration (front to back: safe when moving down)
            uint d = uint(int(new_off + cur) + sh), src = old_off + cur, m = min(end - cur, 4u);
            e[d] = e[src];
            if (m > 1u) e[d + 1u] = e[src + 1u];
            if (m > 2u) e[d + 2u] = e[src + 2u];
            if (m > 3u) e[d + 3u] = e[src + 3u];
            cur += m;
            continue;
        }
        cur = max(cur, end);
        if (x >= kr && y >= ke)
            break;
        if (add_first) {
            sh++;
            y++;
            py = y < ke ? P[y] : n;
        } else {
            sh--;
            cur = px + 1u;
            x++;
            px = x < kr ? P[x] : n;
        }
    }
    // Runs that move up, back to front (in place only).
    if (!reloc) {
        x = kr;
        y = ke;
        cur = n;
        sh = int(ke - kr) - int(kr - k0);
        px = x > k0 ? P[x - 1u] : 0u;
        py = y > kr ? P[y - 1u] : 0u;
        for (;;) {
            bool any = x > k0 || y > kr;
            bool rem_last = x > k0 && (y <= kr || px >= py);
            uint start = !any ? 0u : rem_last ? px + 1u : py;
            if (cur > start && sh > 0) {
                // up to 4 words an iteration, back to front
                uint m = min(cur - start, 4u), src = old_off + cur - 1u, d = uint(int(src) + sh);
                e[d] = e[src];
                if (m > 1u) e[d - 1u] = e[src - 1u];
                if (m > 2u) e[d - 2u] = e[src - 2u];
                if (m > 3u) e[d - 3u] = e[src - 3u];
                cur -= m;
                continue;
            }
            cur = start;
            if (!any)
                break;
            if (rem_last) {
                sh++;
                cur = px;
                x--;
                px = x > k0 ? P[x - 1u] : 0u;
            } else {
                sh--;
                y--;
                py = y > kr ? P[y - 1u] : 0u;
            }
        }
    }
    // The additions, at their places.
    sh = 0;
    x = k0;
    y = kr;
    while (y < ke) {
        if (x < kr && P[x] < P[y]) {
            sh--;
            x++;
        } else {
            e[uint(int(new_off + P[y]) + sh)] = s[eb + y];
            sh++;
            y++;
        }
    }
}
