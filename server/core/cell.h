/* cell.h - what a lattice cell holds, shared by the modules that read the grid. */
#ifndef CELL_H
#define CELL_H

enum { SIM_FREE = 0, SIM_OCCUPIED = 1, SIM_WALL = 2 };

#endif
