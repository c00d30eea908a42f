"""The physics layer of jaxdem: pure functions of one copy (no batch axis), batched by ``vmap`` in
:mod:`jaxdem.simulation`.

Modules: ``materials`` (Material, ContactPair, equivalent properties, Rayleigh time step) ·
``shapes`` (multi-sphere templates) · ``state`` (Bodies, State) · ``neighbors`` (NeighborList, cell
grid, Verlet half list, history remap) · ``contact`` (the contact pipeline normal -> tangential ->
rolling and one registry per aspect) · ``walls`` (wall kinds: planes, cylinders) · ``forces``
(assembly per copy) · ``integrate`` (velocity Verlet, rigid rotation, quaternions).
"""
