<?xml version="1.0"?>
<opencv_storage>
<image_size>640 480</image_size>
<projector_size>1140 912</projector_size>
<M1 type_id="opencv-matrix"><rows>3</rows><cols>3</cols><dt>d</dt><data>1000. 0. 320. 0. 1000. 240. 0. 0. 1.</data></M1>
<M2 type_id="opencv-matrix"><rows>3</rows><cols>3</cols><dt>f</dt><data>1500. 0. 570. 0. 1500. 456. 0. 0. 1.</data></M2>
<R type_id="opencv-matrix"><rows>3</rows><cols>1</cols><dt>d</dt><data>0.1 0.2 0.0</data></R>
<T type_id="opencv-matrix"><rows>3</rows><cols>1</cols><dt>d</dt><data>200. 0. 30.</data></T>
</opencv_storage>
