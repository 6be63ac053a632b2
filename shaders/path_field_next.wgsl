// path_field_next: between two passes of path_field, retire the worklist just processed,
// switch to the other one and write its length into the indirect dispatch arguments
// (x·y workgroups, x at most 32768, so any number of tiles fits the per-dimension limit).
// An empty list dispatches nothing: the host may queue passes past convergence cheaply.

@group(0) @binding(0) var<storage, read_write> state: array<u32>;
@group(0) @binding(1) var<storage, read_write> args: array<u32>;

const ROW: u32 = 32768u;

@compute @workgroup_size(1, 1, 1)
fn main() {
    let par = state[2];
    state[par] = 0u;
    let next = 1u - par;
    state[2] = next;
    let n = state[next];
    if n > 0u {
        state[3] = state[3] + 1u;
    }
    args[0] = min(n, ROW);
    args[1] = (n + ROW - 1u) / ROW;
    args[2] = 1u;
}
