# As run on 2026-12-16: fit the keypoint head to the first 64 training images, with and without
# the cross-ratio term (CR=0|1 env), from the shipped phase-5 file; args: anchor box_features(0|1) fraction lr iterations.
# `CR=1 python overfit_keypoints.py box 0 1.0 1e-3 400` and `CR=0 ...`; logs: overfit_cr1.log, overfit_cr0.log.
"""Sanity: can the keypoint head fit 64 training images? Uses the Trainer with a sliced dataset."""
import os, sys, json, tempfile, torch, time
from pathlib import Path
from yolopose.train import TrainOptions, Trainer
from yolopose.distributed import World
from yolopose.config import get_config
from yolopose.precision import autocast
torch.set_num_threads(1)
cfg=get_config('cpu'); cfg.keypoint_anchor=sys.argv[1]; cfg.keypoint_box_features=sys.argv[2]=='1'
cfg.loss.pose_warmup_iters=0; cfg.loss.cross_ratio=float(os.environ.get('CR','1')); cfg.loss.pose_grad_to_decoder=float(sys.argv[3])
d=os.path.join(os.environ['DATA'], 'ycbsim/train_synt')
import yolopose.train as T
orig=T.open_datasets
def sliced(*a,**k):
    ds=orig(*a,**k); ds.samples=ds.samples[:64]; return ds
T.open_datasets=sliced
opts=TrainOptions(data=[d],config=cfg,out=Path(tempfile.gettempdir(),'overfit_'+'_'.join(sys.argv[1:])),iters=1,batch=16,lr=float(sys.argv[4]),augment=False,cache_features=True,
   feature_cache_dir=Path(tempfile.gettempdir(),'ofcache'),init_from=Path('assets/checkpoints/yolopose_cpu.safetensors'),
   backbone_weights=Path(os.environ['BACKBONES'], 'efficientnet_lite0_imagenet.safetensors'),progress=False,workers=0)
import shutil; shutil.rmtree(opts.out,ignore_errors=True)
from yolopose.distributed import init_world
tr=Trainer(opts,init_world("cpu"))
model,crit,opt=tr.model,tr.criterion,tr.optimizer
for g in opt.param_groups: g['lr']=float(sys.argv[4]) if g['lr']>2e-5 else g['lr']
model.train()
from yolopose.feature_cache import collate_features
t0=time.time()
for it in range(int(sys.argv[5])):
    idx=torch.randperm(64)[:16].tolist()
    feats,targets,_=collate_features([tr.inputs[i] for i in idx])
    with autocast('bf16','cpu'):
        out=model(feats)
    L=crit(out,targets)
    opt.zero_grad(); L['loss'].backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(),0.1); opt.step()
    if it%20==0: print(it, round(L['loss_keypoints'].item(),1), round(L['loss_ce'].item(),3), round(L['loss_rotation'].item(),5), round(time.time()-t0), flush=True)
