from fedgrid.plant.kernel_cache import use_source_keyed_cache

use_source_keyed_cache()  # before any module of the package decorates a kernel
