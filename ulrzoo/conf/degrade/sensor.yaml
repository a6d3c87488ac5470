# A native ULR sensor (ulrzoo/data/sensor.py), not in the paper (its limitations name native ULR hardware):
# pixel binning (exact area mean), Poisson shot noise + Gaussian read noise in electrons, 8-bit quantisation;
# the HR sRGB image is linearised with `gamma` first (the sensor counts photons) and re-encoded after.
# Defaults: a small-pixel CMOS sensor at moderate light; full_well / read_noise set the noise level
# (std at a mean x, linear: sqrt(x / full_well + (read_noise / full_well)^2)).
_target_: ulrzoo.data.sensor.SensorDegradation
lr_size: 16
full_well: 2000.0     # electrons at white
read_noise: 4.0       # electrons rms
gamma: 2.2            # null: no transfer curve (the noise model on the image values directly)
seed: 0               # the noise is a function of (seed, image): the same in every epoch and process
